"""Typed stub of ``krang_env._core``, the Rust core of krang-env. Its docstrings are copies of
the ``///`` docstrings of ``src/python/*.rs``, which ``help()`` shows at runtime:
``tests/test_stub_docs.py`` checks them and the signatures line for line against the built
module, and ``python -m mypy.stubtest krang_env._core`` checks the types.

Krang is modelled as a wheeled inverted pendulum (report sections 3 and 4). Conventions used
throughout:

* State ``s = [phi, phidot, x, xdot]``: body tilt from the upward vertical (rad, positive when
  the body leans toward +x), its rate (rad/s), wheel position (m) and wheel speed (m/s).
* Input ``u``: motor current, A. A positive current drives the wheel toward +x and pushes the
  body back (toward negative ``phi``).
* External force ``F``: N, at the body's centre of mass along the body's normal (toward +x
  when upright).
* Linear state feedback is ``u = -K s`` (python-control convention), ``K`` of shape (1, 4).
* SI units everywhere: rad, m, s, kg, A, N.

Errors follow one mapping: an invalid value raises ``ValueError`` whose message names the
argument and its valid range; an argument of the wrong type (a string for a number, a bool
for a count) raises ``TypeError`` naming the argument; a numerical procedure that fails on the
problem given (a Riccati solve, a matrix exponential) raises :class:`NumericalError`, a
``ValueError``.
"""

# Why one long file: the typed stub of one native module, class by class as the runtime has
# them; tests/test_stub_docs.py keeps each docstring equal to the runtime's.

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar, Final, Literal, final

import numpy as np
from numpy.typing import ArrayLike, NDArray
from typing_extensions import Self, TypeAlias

__all__ = [
    "NumericalError",
    "KrangParams",
    "Simulation",
    "dynamics",
    "energy",
    "linearize",
    "simulate",
    "KalmanFilter",
    "KalmanBank",
    "lqr",
    "dlqr",
    "discretize",
    "kick_bound",
    "tilt_bound",
    "MPC",
    "TaskConfig",
    "Batch",
    "RolloutResult",
    "rollout",
    "episode_cost",
    "_simulation_from_parts",
    "_rollout_result_from_parts",
    "VERSION",
    "DEFAULT_CONTROL_PERIOD",
    "DEFAULT_MAX_SUBSTEP",
    "DEFAULT_MAX_CURRENT",
    "DEFAULT_PHI_LIMIT",
    "DEFAULT_INITIAL_TILT",
    "MAX_NUM_ENVS",
    "MAX_NUM_THREADS",
    "MAX_CONTROL_PERIOD",
    "UNSATURATED_ACTION_LIMIT",
    "MAX_ACTION_DELAY",
    "ASSUMED_SUPPLY_VOLTAGE",
    "DEFAULT_WINDING_RESISTANCE",
    "ASSUMED_CURRENT_TIME_CONSTANT",
    "MAX_BACKLASH",
]

# ----------------------------------------------------------------------------------------------
# Constants and errors
# ----------------------------------------------------------------------------------------------

class NumericalError(ValueError):
    """A numerical procedure of the core (a Riccati solve, a matrix inverse or exponential)
    failed on the problem given. A ValueError: the problem posed was one the core cannot
    solve."""

VERSION: Final[str]
"""The package's version (``Cargo.toml``'s, the one source of it): ``krang_env.__version__``."""

DEFAULT_CONTROL_PERIOD: Final[float]
"""Control period ``T_s``, s: 0.002 (report section 4.4, "currently 2 ms")."""

DEFAULT_MAX_SUBSTEP: Final[float]
"""Longest RK4 substep inside one control period, s: 0.001."""

DEFAULT_MAX_CURRENT: Final[float]
"""Motor-current limit, A: 50.0 (report section 4.3)."""

DEFAULT_PHI_LIMIT: Final[float]
"""Default termination tilt ``|phi|`` of the environments, rad: 0.5 (about 28.6 deg, past the
report's largest recoverable tilt of 21.8 deg, section 4.7)."""

DEFAULT_INITIAL_TILT: Final[float]
"""Default half-width of the uniform starting tilt of the environments, rad: 0.05."""

UNSATURATED_ACTION_LIMIT: Final[float]
"""Bound of the action space without saturation, A: 200.0; commands beyond it act as if
clipped to it."""

MAX_ACTION_DELAY: Final[float]
"""Longest ``action_delay`` accepted, control periods: 250."""

ASSUMED_SUPPLY_VOLTAGE: Final[float]
"""An assumed bus voltage for ``supply_voltage``, V: 24.0 (two 12 V batteries; the report
gives none). Not a default: the voltage limit is off unless set."""

DEFAULT_WINDING_RESISTANCE: Final[float]
"""Default ``winding_resistance``, ohm: 0.3, an assumption (the report gives none): the stall
current at 24 V, 80 A, then lies above the report's 50 A limit."""

ASSUMED_CURRENT_TIME_CONSTANT: Final[float]
"""An assumed ``current_time_constant``, s: 3e-4 (a current-loop bandwidth of about 530 Hz;
the report gives none). Not a default: the lag is off unless set."""

MAX_BACKLASH: Final[float]
"""Widest ``backlash`` accepted, rad at the wheel: 0.1."""

MAX_NUM_ENVS: Final[int]
"""Most envs of one :class:`Batch` (and filters of one :class:`KalmanBank`, envs of one
:func:`rollout`): 2**24 = 16777216."""

MAX_NUM_THREADS: Final[int]
"""Most threads one :class:`Batch` step or :func:`rollout` may use: 256."""

MAX_CONTROL_PERIOD: Final[float]
"""Longest control period accepted, s: 1.0 (twice the longest period of the reproduced
sampling study)."""

# ----------------------------------------------------------------------------------------------
# Parameters
# ----------------------------------------------------------------------------------------------

@final
class KrangParams:
    """Physical parameters of Krang, SI units; immutable.

    Defaults are the values of the report's MATLAB listing (section 4). Construct with keyword
    overrides, e.g. ``KrangParams(body_mass=120.0)``. Each field must lie in its range:
    ``wheel_mass`` [1e-3, 1e4] kg, ``body_mass`` [1e-3, 1e5] kg, ``viscous_friction``
    [0, 1e4] N s, ``body_inertia`` [1e-6, 1e5] kg m^2, ``gravity`` [0, 100] m/s^2,
    ``com_height`` [1e-3, 100] m, ``torque_per_amp`` [1e-3, 1e3] N m/A, ``wheel_radius``
    [1e-3, 10] m, ``wheel_inertia`` [1e-6, 1e4] kg m^2, ``rotor_inertia`` [1e-9, 1] kg m^2,
    ``gear_ratio`` [1e-2, 1e4], ``coulomb_kinetic`` and ``coulomb_static`` [0, 10]: about
    three orders of magnitude either side of the listing, within which the equations of
    motion stay finite.

    Raises:
        ValueError: an unknown field name (the message names it and lists the valid ones), or
            an invalid value (the message names the field and its valid range).
        TypeError: a value that is not a real number.

    Instances compare equal field by field, pickle, and are not hashable. Setting an attribute
    raises ``AttributeError``.
    """

    fields: ClassVar[tuple[str, ...]]
    """The 13 field names, in declaration order (the order of ``to_dict`` and ``repr``)."""

    __hash__: ClassVar[None]  # type: ignore[assignment]

    def __new__(
        cls,
        *,
        wheel_mass: float = ...,
        body_mass: float = ...,
        viscous_friction: float = ...,
        body_inertia: float = ...,
        gravity: float = ...,
        com_height: float = ...,
        torque_per_amp: float = ...,
        wheel_radius: float = ...,
        wheel_inertia: float = ...,
        rotor_inertia: float = ...,
        gear_ratio: float = ...,
        coulomb_kinetic: float = ...,
        coulomb_static: float = ...,
    ) -> Self: ...
    @property
    def wheel_mass(self) -> float:
        """M, kg: mass of the two wheels; 9.32 (section 4 listing)."""
    @property
    def body_mass(self) -> float:
        """m, kg: mass of the body (rest of the robot); 135.18 (section 4 listing)."""
    @property
    def viscous_friction(self) -> float:
        """b, N*s: viscous friction, torque b*xdot; 0.8 (section 4 listing, section 3.2.1)."""
    @property
    def body_inertia(self) -> float:
        """I, kg*m^2: body inertia about its centre of mass; 30 (section 4 listing)."""
    @property
    def gravity(self) -> float:
        """g, m/s^2: gravitational acceleration; 9.8 (section 4 listing)."""
    @property
    def com_height(self) -> float:
        """l, m: wheel axle to body centre of mass; 0.25 (section 4 listing)."""
    @property
    def torque_per_amp(self) -> float:
        """K_f (TorquePerAmp), N*m/A, both wheels; 2 * 0.85 = 1.7 (section 4 listing)."""
    @property
    def wheel_radius(self) -> float:
        """r, m: wheel radius; 10 in = 0.254 (section 4 listing)."""
    @property
    def wheel_inertia(self) -> float:
        """I_w, kg*m^2: wheel inertia about the axle; 4.66 * (0.8 r)^2 (section 4 listing)."""
    @property
    def rotor_inertia(self) -> float:
        """I_m, kg*m^2: motor rotor inertia; 1.6e-4 (section 4 listing)."""
    @property
    def gear_ratio(self) -> float:
        """eta, dimensionless: motor-to-wheel gear ratio; 15 (section 4 listing)."""
    @property
    def coulomb_kinetic(self) -> float:
        """mu_k, dimensionless: kinetic Coulomb friction of the gearbox; 0 (eq. 23, unused)."""
    @property
    def coulomb_static(self) -> float:
        """mu_s, dimensionless: static Coulomb friction of the gearbox; 0 (eq. 23, unused)."""
    def replace(
        self,
        *,
        wheel_mass: float = ...,
        body_mass: float = ...,
        viscous_friction: float = ...,
        body_inertia: float = ...,
        gravity: float = ...,
        com_height: float = ...,
        torque_per_amp: float = ...,
        wheel_radius: float = ...,
        wheel_inertia: float = ...,
        rotor_inertia: float = ...,
        gear_ratio: float = ...,
        coulomb_kinetic: float = ...,
        coulomb_static: float = ...,
    ) -> KrangParams:
        """A copy with the given fields changed (validated as in the constructor); ``self`` is
        unchanged."""
    def to_dict(self) -> dict[str, float]:
        """All 13 fields as ``{name: value}``, in declaration order;
        ``KrangParams(**p.to_dict()) == p``."""
    def __eq__(self, other: object, /) -> bool: ...
    def __ne__(self, other: object, /) -> bool: ...
    def __repr__(self) -> str: ...
    def __getnewargs_ex__(self) -> tuple[tuple[()], dict[str, float]]:
        """Pickling support: ``((), self.to_dict())``."""

# ----------------------------------------------------------------------------------------------
# Plant
# ----------------------------------------------------------------------------------------------

def dynamics(
    state: ArrayLike,
    current: float,
    force: float = ...,
    params: KrangParams | None = None,
) -> NDArray[np.float64]:
    """Time derivative of the state (eq. 19 with the friction torque of section 3.2.1).

    Args:
        state: ``[phi, phidot, x, xdot]`` (rad, rad/s, m, m/s), shape (4,) or (1, 4), within
            ``|phi| <= 1e5``, ``|phidot| <= 100``, ``|x| <= 1e6``, ``|xdot| <= 100``.
        current: motor current ``u``, A, finite; applied as given (no saturation here).
        force: external force ``F``, N, at the centre of mass along the body's normal, finite.
        params: the plant; ``None`` for the defaults.

    Returns:
        ``[phidot, phiddot, xdot, xddot]`` (rad/s, rad/s^2, m/s, m/s^2), shape (4,).

    The listing's ``m*I^2`` in ``del`` is read as ``m*l^2``. The friction torque is
    ``tau_f = b xdot`` plus, when ``coulomb_kinetic`` or ``coulomb_static`` is non-zero, the
    Coulomb term of eq. 23 (the wheel counts as stuck for ``|xdot| <= 1e-4`` m/s).

    Raises:
        ValueError: ``state`` of the wrong shape or beyond its limits, non-finite ``current``
            or ``force``.
    """

def energy(state: ArrayLike, params: KrangParams | None = None) -> float:
    """Total mechanical energy, J, of ``state = [phi, phidot, x, xdot]`` (shape (4,) or (1, 4)):

    ``1/2 (M + m) xdot^2 + m l xdot phidot cos(phi) + 1/2 (m l^2 + I) phidot^2
    + 1/2 I_w (xdot / r)^2 + 1/2 eta^2 I_m (xdot / r - phidot)^2 + m g l cos(phi)``.

    Conserved by ``dynamics`` when ``b``, ``mu_k``, ``mu_s``, the current and the force are all 0.

    Raises:
        ValueError: ``state`` of the wrong shape, non-finite or beyond the state limits
            (``|phi| <= 1e5`` rad, ``|phidot| <= 100`` rad/s, ``|x| <= 1e6`` m,
            ``|xdot| <= 100`` m/s).
    """

def linearize(params: KrangParams | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The linearisation ``sdot = A s + B u`` of ``dynamics`` about the upright rest state
    ``s = 0, u = 0, F = 0`` (section 3.3), ``u`` the motor current in A.

    Returns:
        ``(A, B)``: ``A`` of shape (4, 4) (entries in 1/s and 1/s^2), ``B`` of shape (4, 1)
        (per A). With the report's ``A_ = m l^2 + I + eta^2 I_m``, ``B_ = m l - eta^2 I_m / r``,
        ``C_ = m r l - eta^2 I_m``, ``D_ = (m + M) r + I_w / r + eta^2 I_m / r`` and
        ``E = A_ D_ - B_ C_``::

            A = [[0,               1, 0, 0],
                 [D_ m g l / E,    0, 0,  (B_ + D_) b / E],
                 [0,               0, 0, 1],
                 [-C_ m g l / E,   0, 0, -(A_ + C_) b / E]]
            B = [[0], [-(B_ + D_) K_f / E], [0], [(A_ + C_) K_f / E]]

        i.e. the section-3.3 matrix divided by ``E`` once (the report prints a second
        ``1/(AD - BC)``). Coulomb friction is left out. ``lqr(*linearize(), np.eye(4), 1)``
        gives the report's gain ``K = [-225.8715, -70.5301, -1.0000, -7.8310]``.
    """

@final
class Simulation:
    """A closed-loop trajectory over ``n`` control periods, returned by :func:`simulate` (not
    constructible from Python)."""

    @property
    def t(self) -> NDArray[np.float64]:
        """Times of the states, s: ``0, T_s, ..., n T_s``; shape (n + 1,)."""
    @property
    def states(self) -> NDArray[np.float64]:
        """States ``[phi, phidot, x, xdot]`` (rad, rad/s, m, m/s) at those times; shape
        (n + 1, 4)."""
    @property
    def currents(self) -> NDArray[np.float64]:
        """Applied (saturated) motor current held over each period, A; shape (n,)."""
    @property
    def forces(self) -> NDArray[np.float64]:
        """Mean external force over each period, N; shape (n,). A period the impulse window
        covers only partly shows the covered fraction of the force."""
    @property
    def diverged(self) -> bool:
        """Whether the state stopped being finite (in practice only without saturation); the
        arrays then end at the last finite state."""
    def __repr__(self) -> str: ...

def simulate(
    initial_state: ArrayLike,
    duration: float,
    *,
    gains: ArrayLike | None = None,
    control_period: float = ...,
    max_current: float | None = ...,
    impulse: tuple[float, float, float] | None = None,
    params: KrangParams | None = None,
    max_substep: float = ...,
) -> Simulation:
    """Simulates the report's closed loop (section 4): ``u = -K s`` on the true state,
    computed at the start of each control period and held over it (zero-order hold), clipped
    to ``[-max_current, max_current]``, integrated by fixed-step RK4.

    Args:
        initial_state: ``[phi, phidot, x, xdot]`` (rad, rad/s, m, m/s), shape (4,) or (1, 4),
            within ``|phi| <= 1e5``, ``|phidot| <= 100``, ``|x| <= 1e6``, ``|xdot| <= 100``.
        duration: simulated time, s, finite and >= 0; rounded up to whole control periods
            (``n = ceil(duration / control_period)``).
        gains: ``K``, shape (4,) or (1, 4) (as returned by :func:`lqr`), finite; ``None``:
            ``u = 0`` (the uncontrolled body of section 4.1).
        control_period: ``T_s``, s, in (0, :data:`MAX_CONTROL_PERIOD`]; default
            :data:`DEFAULT_CONTROL_PERIOD`.
        max_current: current limit, A, finite and > 0; ``None``: no saturation; default
            :data:`DEFAULT_MAX_CURRENT`.
        impulse: ``(force_N, start_s, duration_s)``: a force at the centre of mass over
            ``[start, start + duration)``, all finite, ``|force| <= 1e5`` N, duration >= 0.
            Periods are split at the window's edges, so a window off the control grid is
            applied exactly.
        params: the plant; ``None`` for the defaults.
        max_substep: longest RK4 substep, s, in (0, 0.01], at least
            ``control_period / 1e6``. Each period (or piece of one) is split into equal
            substeps no longer than this.

    Returns:
        The trajectory. The simulation never stops on a fall: the uncontrolled body swings
        through full turns. It ends early only if the state stops being finite
        (``diverged``).

    Raises:
        ValueError: an argument out of range or of the wrong shape (the message names it), or
            ``impulse`` a tuple of the wrong length.
        MemoryError: the trajectory's arrays could not be allocated.
        KeyboardInterrupt: Ctrl-C during the call (it stops within milliseconds).
        TypeError: an argument of the wrong type (e.g. ``impulse`` not a tuple of numbers,
            ``params`` not a :class:`KrangParams`).
    """

# ----------------------------------------------------------------------------------------------
# LQR tools
# ----------------------------------------------------------------------------------------------

def lqr(
    A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.complex128]]:
    """Continuous-time linear-quadratic regulator, python-control conventions.

    For ``xdot = A x + B u`` and the control law ``u = -K x``, minimises
    ``J = integral_0^inf (x^T Q x + u^T R u) dt``. ``K = R^-1 B^T S`` with ``S`` the stabilising
    solution of ``A^T S + S A - S B R^-1 B^T S + Q = 0``.

    Args:
        A: (n, n). B: (n, m). Q: (n, n) symmetric positive semidefinite. R: (m, m) symmetric
            positive definite. All finite. A scalar counts as 1x1 and a 1-D array as a single
            row (so ``R=1`` works for one input).

    Returns:
        ``(K, S, E)``: ``K`` (m, n) float64, ``S`` (n, n) float64 symmetric PSD (the optimal cost
        from ``x0`` is ``x0^T S x0``), ``E`` (n,) complex128, the eigenvalues of ``A - B K``
        (all with negative real part), sorted by real part, then imaginary part.

    Raises:
        ValueError: a wrong shape, a non-finite entry, an asymmetric or indefinite ``Q``, an ``R``
            that is not positive definite (the message names the argument); or no stabilising
            solution (``(A, B)`` not stabilisable or ``(A, Q)`` not detectable).
    """

def dlqr(
    A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.complex128]]:
    """Discrete-time linear-quadratic regulator, python-control conventions.

    For ``x[k+1] = A x[k] + B u[k]`` and ``u[k] = -K x[k]``, minimises
    ``J = sum_k (x[k]^T Q x[k] + u[k]^T R u[k])``. ``K = (R + B^T S B)^-1 B^T S A`` with ``S``
    the stabilising solution of ``A^T S A - S - A^T S B (R + B^T S B)^-1 B^T S A + Q = 0``.

    Arguments, shapes and errors as for :func:`lqr`; ``E`` (the eigenvalues of ``A - B K``) lie
    strictly inside the unit circle. Pass a sampled model, e.g. from :func:`discretize`.
    """

def discretize(A: ArrayLike, B: ArrayLike, dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Exact zero-order-hold discretisation of ``xdot = A x + B u`` with sample time ``dt`` (s).

    Returns:
        ``(Ad, Bd)`` with ``Ad = e^(A dt)`` and ``Bd = integral_0^dt e^(A tau) dtau B``, of the
        shapes of ``A`` (n, n) and ``B`` (n, m); as ``scipy.signal.cont2discrete(...,
        method="zoh")``. Valid for singular ``A``.

    Raises:
        ValueError: ``A`` not square, ``B`` without n rows, a non-finite entry, ``dt`` not finite
            and > 0 (the message names the argument), or overflow of the exponential.
    """

def kick_bound(
    duration: float,
    *,
    control_period: float | None = None,
    max_current: float = ...,
    params: KrangParams | None = None,
) -> float:
    """The largest kick, N, that a current-limited controller can recover the linearised plant
    from: a force of either sign at the centre of mass over ``duration`` s, from rest at upright
    (the null-controllable bound).

    With ``lam`` the unstable eigenvalue of ``A`` (:func:`linearize`), ``w`` its left
    eigenvector, ``b = w^T B`` and ``e = w^T E`` (``E`` the force column), the mode
    ``z = w^T s`` is recoverable while ``|z| < |b| u_max / lam``, and a kick opposed at full
    current from its first instant stays inside while
    ``F < |b| u_max / |e| * e^(lam T) / (e^(lam T) - 1)`` (22.24 kN for 0.1 s, 50 A, the
    nominal plant; ``|b| u_max / |e|`` = 6.21 kN for a force held for ever).

    Args:
        duration: the kick's length ``T``, s, finite and > 0.
        control_period: ``None``: the bound above, for a controller that acts continuously.
            A period ``h``, s, in (0, :data:`MAX_CONTROL_PERIOD`]: the bound for a controller
            that holds its current over each period (zero-order hold) and first sees a kick
            starting at a period boundary one period later (its first command was chosen at
            rest), as in the envs: the bound above times ``e^(-lam h)`` (22.10 kN at 2 ms).
        max_current: the current limit ``u_max``, A, finite and > 0.
        params: the plant; ``None`` for the defaults.

    Returns:
        The bound, N; ``inf`` for a plant without an unstable mode (no gravity).

    Raises:
        ValueError: an argument out of range (the message names it and its range).
        NumericalError: the plant has no single real unstable mode.
    """

def tilt_bound(*, max_current: float = ..., params: KrangParams | None = None) -> float:
    """The largest tilt ``|phi0|``, rad, from rest (``phidot = x = xdot = 0``) that a
    current-limited controller can recover the linearised plant from:
    ``|b| u_max / (lam |w_phi|)``, the unstable mode's recoverable strip
    ``|w^T s| < |b| u_max / lam`` (see :func:`kick_bound`) at ``s = [phi0, 0, 0, 0]``; 0.483 rad
    (27.7 degrees) for 50 A and the nominal plant. A controller holding its current over a
    period has the same strip, so the period does not enter.

    Args:
        max_current: the current limit ``u_max``, A, finite and > 0.
        params: the plant; ``None`` for the defaults.

    Returns:
        The bound, rad; ``inf`` for a plant without an unstable mode (no gravity).

    Raises:
        ValueError: an argument out of range (the message names it and its range).
        NumericalError: the plant has no single real unstable mode.
    """

@final
class MPC:
    """Linear MPC with the current limit as a hard constraint, on the exact zero-order-hold
    model of the linearisation at ``control_period``, with the discrete Riccati solution for
    ``(Q, R)`` as terminal cost, solved by the Clarabel QP solver.

    Each call minimises ``sum_{k<H} (x_k^T Q x_k + R u_k^2) + x_H^T P x_H`` subject to
    ``|u_k| <= max_current`` over the predictions from the given states and returns ``u_0``.
    Where every input of the LQR sequence ``-K (A_d - B_d K)^k x_0`` over the horizon is within
    the limit (and the unstable mode stays within its limit below), that sequence is the
    optimum and ``-K x_0``, exactly :func:`dlqr`'s action, is returned without a solve. The
    look-ahead is made cheap by move-blocking: 10 single periods, then blocks of doubling
    length holding one input each. The predictions also keep the unstable mode ``z = w^T x``
    within 70 % of its recoverable strip, softly: a short horizon's terminal cost otherwise
    lets the optimum ride the strip's edge to brake the wheels, where the nonlinear body falls.

    Args:
        params: the model the predictions use; ``None`` for the defaults.
        Q: state weight, (4, 4) symmetric positive semidefinite; ``None``: the identity.
        R: current weight, a number > 0 or (1, 1); ``None``: 1.
        horizon: ``H``, periods, 1 to 2000; default 400.
        control_period: s, in (0, :data:`MAX_CONTROL_PERIOD`]; default 2 ms.
        max_current: the limit, A, finite and > 0; default :data:`DEFAULT_MAX_CURRENT`.
        num_threads: threads a batch of states is solved on, 1 to :data:`MAX_NUM_THREADS`;
            results do not depend on it.

    Raises:
        ValueError: an argument out of range (the message names it); NumericalError if the
            Riccati equation has no stabilising solution.
    """

    def __new__(
        cls,
        params: KrangParams | None = None,
        *,
        Q: ArrayLike | None = None,
        R: ArrayLike | None = None,
        horizon: int = ...,
        control_period: float = ...,
        max_current: float = ...,
        num_threads: int = ...,
    ) -> Self: ...
    def control(self, states: ArrayLike) -> NDArray[np.float64]:
        """The currents, A, for states ``(N, 4)`` (or one state ``(4,)``) ``[phi, phidot, x,
        xdot]``: shape ``(N,)``, each within ``+-max_current``. Solved with the GIL released,
        on ``num_threads`` threads; row ``i`` depends on state ``i`` alone.

        Raises:
            ValueError: ``states`` of the wrong shape, not finite or beyond 1e6 in a component;
                NumericalError if the QP solver fails at a state (the message names it).
        """
    def unconstrained(self, state: ArrayLike) -> bool:
        """Whether no constraint is active at ``state`` (4,): the returned current is then
        ``-K state``, exactly :func:`dlqr`'s action, found without a solve."""
    def solve(self, state: ArrayLike) -> NDArray[np.float64]:
        """The blocked QP's optimal inputs at ``state`` (4,), one per block, A, always through the
        solver (for checks against another QP solver)."""
    @property
    def K(self) -> NDArray[np.float64]:
        """``K``, (1, 4): dlqr's gain for the same model and weights."""
    @property
    def horizon(self) -> int:
        """The horizon ``H``, periods."""
    @property
    def block_lengths(self) -> list[int]:
        """The block lengths of the horizon, periods (they sum to ``horizon``)."""
    @property
    def max_current(self) -> float:
        """The current limit, A."""
    @property
    def control_period(self) -> float:
        """The control period, s."""

# ----------------------------------------------------------------------------------------------
# Kalman filter
# ----------------------------------------------------------------------------------------------

@final
class KalmanFilter:
    """The discrete Kalman filter of section 4.9.1 (eq. 28) on ``x = [phi, phidot]`` (rad,
    rad/s), both measured:

    ``x[k+1] = A x[k] + w``, ``A = [[1, T_s], [0, 1]]``, ``w ~ N(0, Q)``;
    ``z[k] = x[k] + v``, ``v ~ N(0, R)``.

    Starts from ``x = 0``, ``P = P0 = I``.

    Args:
        sample_time: ``T_s``, s, finite and > 0.
        process_noise: ``Q``, (2, 2), symmetric positive semidefinite; default ``1e-3 I``.
        measurement_noise: ``R``, (2, 2), symmetric positive definite; default ``I``.

    Raises:
        ValueError: an invalid argument (the message names it).
    """

    def __new__(
        cls,
        sample_time: float = ...,
        process_noise: ArrayLike | None = None,
        measurement_noise: ArrayLike | None = None,
    ) -> Self: ...
    def reset(self, x0: ArrayLike | None = None) -> None:
        """Restarts from the estimate ``x0 = [phi, phidot]`` (shape (2,) or (1, 2); default zeros)
        with ``P = I``. Raises ``ValueError`` naming ``x0`` for a wrong shape or non-finite
        entry."""
    def predict(self) -> None:
        """Time update over one sample: ``x <- A x``, ``P <- A P A^T + Q`` (afterwards
        ``estimate``/``covariance`` are the prior)."""
    def update(self, z: ArrayLike) -> None:
        """Measurement update with ``z = [phi, phidot]`` (rad, rad/s; shape (2,) or (1, 2),
        finite), Joseph form; afterwards ``estimate``/``covariance`` are the posterior. Raises
        ``ValueError`` naming ``z``."""
    def step(self, z: ArrayLike) -> NDArray[np.float64]:
        """``predict()`` then ``update(z)``; returns the posterior estimate ``[phi, phidot]``,
        shape (2,). After it, ``covariance`` is the posterior covariance."""
    @property
    def estimate(self) -> NDArray[np.float64]:
        """The current estimate ``[phi, phidot]`` (rad, rad/s), shape (2,): the posterior after
        ``update``/``step``, the prior after ``predict``."""
    @property
    def covariance(self) -> NDArray[np.float64]:
        """The error covariance ``P`` of the current estimate, (2, 2) (posterior after
        ``update``/``step``, prior after ``predict``)."""
    @property
    def sample_time(self) -> float:
        """``T_s``, s."""
    def __getnewargs_ex__(self) -> tuple[tuple[()], dict[str, Any]]: ...
    def __getstate__(self) -> tuple[list[float], list[list[float]]]: ...
    def __setstate__(self, state: tuple[Sequence[float], Sequence[Sequence[float]]]) -> None: ...
    def __repr__(self) -> str: ...

@final
class KalmanBank:
    """``num_filters`` independent :class:`KalmanFilter` s (same ``T_s``, ``Q``, ``R``), one per
    env, for policies that estimate ``[phi, phidot]`` across a batch.

    Args:
        num_filters: N, 1 to :data:`MAX_NUM_ENVS`.
        sample_time: ``T_s``, s, finite and > 0.
        process_noise: ``Q``, (2, 2), symmetric positive semidefinite; default ``1e-3 I``.
        measurement_noise: ``R``, (2, 2), symmetric positive definite; default ``I``.

    Raises:
        ValueError: an invalid argument (the message names it).
    """

    def __new__(
        cls,
        num_filters: int,
        sample_time: float = ...,
        process_noise: ArrayLike | None = None,
        measurement_noise: ArrayLike | None = None,
    ) -> Self: ...
    def track(self, z: ArrayLike, episode_start: Sequence[bool]) -> NDArray[np.float64]:
        """Filters one measurement ``[phi, phidot]`` (rad, rad/s) per env.

        Args:
            z: measurements, shape (N, 2). Not checked for finiteness: a NaN propagates into
                that filter's estimate.
            episode_start: N flags; filter ``i`` restarts from ``z[i]`` (``P = I``) and returns
                it unchanged where true, else it runs ``predict`` then ``update(z[i])``.

        Returns:
            The estimates, (N, 2).

        Raises:
            ValueError: ``z`` not of shape (N, 2) or ``episode_start`` not of length N.
        """
    def __getnewargs_ex__(self) -> tuple[tuple[int], dict[str, Any]]: ...
    def __getstate__(self) -> list[tuple[list[float], list[list[float]]]]: ...
    def __setstate__(self, state: Sequence[tuple[Sequence[float], Sequence[Sequence[float]]]]) -> None: ...
    def __len__(self) -> int: ...

# ----------------------------------------------------------------------------------------------
# Environment core
# ----------------------------------------------------------------------------------------------

_InfoArrays: TypeAlias = tuple[
    NDArray[np.float64],  # true states [phi, phidot, x, xdot], (N, 4)
    NDArray[np.float64],  # applied current over the last period, A, (N,) (0 after a reset)
    NDArray[np.float64],  # mean external force over the last period, N, (N,) (0 after a reset)
    NDArray[np.float64],  # time since the episode started, s, (N,)
    NDArray[np.bool_],  # the episode ended because the physics diverged, (N,)
]

@final
class TaskConfig:
    """The task shared by every env of a :class:`Batch` (immutable; keyword-only arguments).

    The keywords are exactly the task arguments of ``krang_env.KrangBalanceEnv`` (plus
    ``max_episode_steps``); :meth:`defaults` gives every default, and each argument reads back
    as a property of the same name. Every value is checked here, once, for every front end.

    Args:
        params: nominal plant; ``None`` for the defaults.
        control_period: ``T_s``, s, in (0, :data:`MAX_CONTROL_PERIOD`] (default
            :data:`DEFAULT_CONTROL_PERIOD`).
        max_substep: longest RK4 substep, s, in (0, 0.01], at least ``control_period / 1e6``
            (default :data:`DEFAULT_MAX_SUBSTEP`).
        max_current: current limit, A, > 0; ``None``: no saturation (default
            :data:`DEFAULT_MAX_CURRENT`).
        phi_limit: an episode terminates when ``|phi| > phi_limit``, rad, > 0 (default
            :data:`DEFAULT_PHI_LIMIT`).
        x_limit: an episode terminates when ``|x| > x_limit``, m, > 0; ``None``: never.
        max_episode_steps: truncation after this many env steps (decisions, >= 1); ``None``:
            never.
        action_repeat: control periods each env step holds the commanded current for, an int
            >= 1, with at most 1e6 RK4 substeps per env step in all. The step's reward is the
            sum over those periods; termination is checked after every period and the step
            stops at the first that terminates; kicks act as if the current were commanded
            every period; the observation is measured (and its noise drawn) once, at the end
            of the step.
        initial_state_range: half-widths (4,) of the uniform starting state around 0 (rad,
            rad/s, m, m/s), each in ``[0, limit]`` with the state limits ``(1e5, 100, 1e6,
            100)``; ``None``: ``[DEFAULT_INITIAL_TILT, 0, 0, 0]``.
        noise_std: standard deviations (4,) of Gaussian measurement noise per state component,
            each in ``[0, limit]`` (the same limits); ``None``: zeros (section 4.9).
        phi_bias: constant error added to the measured ``phi``, rad, in ``[-pi, pi]`` (section
            4.8.4).
        noise_std_range: per-episode noise std instead of ``noise_std``: shape (4, 2), a
            ``(low, high)`` per component of ``[phi, phidot, x, xdot]`` (rad, rad/s, m, m/s),
            ``0 <= low <= high <= limit`` (the state limits); each reset draws every
            component's std uniformly from its range. ``None`` (default): ``noise_std`` applies.
            Exclusive of a non-zero ``noise_std``.
        phi_bias_range: per-episode bias on the measured ``phi`` instead of ``phi_bias``:
            ``(low, high)`` rad, ``-pi <= low <= high <= pi``, drawn uniformly at each reset.
            ``None`` (default): ``phi_bias`` applies. Exclusive of a non-zero ``phi_bias``.
        kick_probability: chance of a kick per episode, in [0, 1]; 0 disables kicks.
        kick_magnitude: uniform range ``(low, high)`` of the kick force magnitude, N,
            ``0 <= low <= high <= 1e5``; the sign is drawn at random.
        kick_start: uniform range ``(low, high)`` of the kick start time, s, ``0 <= low <= high``.
        kick_duration: kick length, s, >= 0.
        param_ranges: ``{field: (low, high)}``: the true value of a :class:`KrangParams` field
            is the nominal one times a factor drawn uniformly from ``[low, high]`` each episode,
            ``0 < low <= high``, the resulting values within the field's range (section 4.8).
        reward_state_weights: diagonal of ``Q`` (4,), >= 0; ``None``: ones.
        reward_current_weight: ``R``, per A^2, >= 0.
        reward_cost_scale: cost at which the reward reaches 0, > 0; default ``R * (50 A)^2``
            = 2500.
        sensor_period: control periods per sensor sample, an int in ``[1, 1000]`` (default 1):
            the state is sampled at the end of every ``sensor_period``-th period of an episode
            (and at reset), and between samples the observation holds the last one (noise and
            bias included).
        sensor_encoder_cpr: wheel encoder counts per wheel revolution relative to the body, an
            int in ``[1, 2**30]``, or ``None`` (default: x and xdot exact). The measured x is
            ``r * (count * 2 pi / cpr + phi)``, the count floored from the wheel's angle
            relative to the body ``x / r - phi``; xdot is ``r * (count difference * 2 pi / cpr
            / sample period + phidot)``, with the nominal radius ``r``.
        sensor_tilt_tau: time constant ``tau`` of the complementary filter, s, in ``[0, 1e4]``,
            or ``None`` (default: phi and phidot exact); it switches the IMU on. phidot is the
            gyro's reading ``phidot + b + n_g``; phi is the filter's ``a (phi_est + gyro T) +
            (1 - a) phi_acc`` with ``a = tau / (tau + T)``, ``T`` the sample period, started at
            reset from the accelerometer's tilt ``phi_acc = phi + n_a``.
        sensor_gyro_noise: std of the gyro's white noise ``n_g`` per sample, rad/s, in
            ``[0, 100]`` (default 0).
        sensor_gyro_bias_walk: std of the gyro bias's random walk, rad/s per sqrt(s), in
            ``[0, 100]`` (default 0): each sample adds a step of std ``walk * sqrt(T)``.
        sensor_gyro_bias_range: ``(low, high)`` rad/s, ``-100 <= low <= high <= 100``: the
            gyro's bias at reset, drawn uniformly; ``None`` (default): 0.
        sensor_accel_noise: std of the accelerometer's tilt noise ``n_a`` per sample, rad, in
            ``[0, pi]`` (default 0). The gyro and accelerometer keywords need
            ``sensor_tilt_tau``.
        action_delay: latency of the command, control periods, in ``[0, 250]``, integer or
            fractional (a fraction splits the period: the older command holds until
            ``fraction * control_period``); commands before the episode are 0. 0: none.
        action_delay_range: per-episode latency ``(low, high)`` periods, ``0 <= low <= high
            <= 250``, drawn uniformly at each reset; ``None``: ``action_delay`` applies.
            Exclusive of a non-zero ``action_delay``.
        current_time_constant: ``tau`` of the drive's current loop, s, in ``[0, 1]``: the
            current follows the (delayed, saturated) command as a first-order lag. 0: at once.
        supply_voltage: bus voltage ``V`` of the drive, V, in ``(0, 1e4]``: the current is
            bounded by ``(+-V - k_e * omega_m) / winding_resistance`` at the motor speed
            ``omega_m = gear_ratio * (xdot / r - phidot)``, ``k_e = torque_per_amp / (2 *
            gear_ratio)``. ``None`` (default): no voltage limit.
        supply_voltage_range: per-episode bus voltage ``(low, high)`` V, ``0 < low <= high <=
            1e4``, drawn uniformly at each reset; ``None``: ``supply_voltage`` applies.
            Exclusive of ``supply_voltage``.
        winding_resistance: ``R_m`` of one motor, ohm, in ``(0, 100]``, read only under a
            voltage limit (default :data:`DEFAULT_WINDING_RESISTANCE`, an assumption).
        backlash: total width of the gear's dead band between motor and wheel, rad at the
            wheel, in ``[0, 0.1]`` (:data:`MAX_BACKLASH`): the wheel turns that far against the
            gear's output without contact; the rotor (``gear_ratio**2 * rotor_inertia``) is
            driven alone in the gap and meets the wheel in a plastic impact. Each episode
            starts in the middle of the gap. 0 (default): the rigid drive train.
        backlash_range: per-episode width ``(low, high)`` rad, ``0 <= low <= high <= 0.1``,
            drawn uniformly at each reset; ``None``: ``backlash`` applies. Exclusive of a
            non-zero ``backlash``.

    The per-period reward is ``1 - min((s^T Q s + R u^2) / cost_scale, 1)``, in [0, 1].

    Raises:
        ValueError: an invalid value (the message names the argument and its valid range).
        TypeError: an argument of the wrong type, or an unknown keyword (the message names it).
    """

    def __new__(
        cls,
        *,
        params: KrangParams | None = None,
        control_period: float = ...,
        max_substep: float = ...,
        max_current: float | None = ...,
        phi_limit: float = ...,
        x_limit: float | None = None,
        max_episode_steps: int | None = None,
        action_repeat: int = ...,
        initial_state_range: ArrayLike | None = None,
        noise_std: ArrayLike | None = None,
        phi_bias: float = ...,
        noise_std_range: ArrayLike | None = None,
        phi_bias_range: tuple[float, float] | None = None,
        kick_probability: float = ...,
        kick_magnitude: tuple[float, float] = ...,
        kick_start: tuple[float, float] = ...,
        kick_duration: float = ...,
        param_ranges: dict[str, tuple[float, float]] | None = None,
        reward_state_weights: ArrayLike | None = None,
        reward_current_weight: float = ...,
        reward_cost_scale: float = ...,
        sensor_period: int = ...,
        sensor_encoder_cpr: int | None = None,
        sensor_tilt_tau: float | None = None,
        sensor_gyro_noise: float = ...,
        sensor_gyro_bias_walk: float = ...,
        sensor_gyro_bias_range: tuple[float, float] | None = None,
        sensor_accel_noise: float = ...,
        action_delay: float = ...,
        action_delay_range: tuple[float, float] | None = None,
        current_time_constant: float = ...,
        supply_voltage: float | None = None,
        supply_voltage_range: tuple[float, float] | None = None,
        winding_resistance: float = ...,
        backlash: float = ...,
        backlash_range: tuple[float, float] | None = None,
    ) -> Self: ...
    @staticmethod
    def argument_names() -> list[str]:
        """The names of the task arguments (the constructor's keywords), in order."""
    @staticmethod
    def defaults() -> dict[str, Any]:
        """The default of every task argument, as a dict keyed by the argument names."""
    def to_dict(self) -> dict[str, Any]:
        """Every task argument of this config, as a dict keyed by the argument names: passed
        back as keywords, it builds an equal config."""
    def __getnewargs_ex__(self) -> tuple[tuple[()], dict[str, Any]]: ...
    def __eq__(self, other: object, /) -> bool: ...
    @property
    def params(self) -> KrangParams:
        """The nominal plant."""
    @property
    def control_period(self) -> float:
        """Control period ``T_s``, s."""
    @property
    def max_substep(self) -> float:
        """Longest RK4 substep, s."""
    @property
    def max_current(self) -> float | None:
        """Current limit, A, or ``None``."""
    @property
    def phi_limit(self) -> float:
        """Termination tilt, rad."""
    @property
    def x_limit(self) -> float | None:
        """Termination distance, m, or ``None``."""
    @property
    def max_episode_steps(self) -> int | None:
        """Truncation step count (env steps), or ``None``."""
    @property
    def action_repeat(self) -> int:
        """Control periods each env step holds the commanded current for."""
    @property
    def initial_state_range(self) -> list[float]:
        """Half-widths of the uniform starting state ``[phi, phidot, x, xdot]``."""
    @property
    def noise_std(self) -> list[float]:
        """Standard deviations of the measurement noise per state component."""
    @property
    def phi_bias(self) -> float:
        """Constant error added to the measured phi, rad."""
    @property
    def noise_std_range(self) -> list[tuple[float, float]] | None:
        """Per-episode ranges ``(low, high)`` of the noise std per state component, or ``None``."""
    @property
    def phi_bias_range(self) -> tuple[float, float] | None:
        """Per-episode range ``(low, high)`` of the bias on phi, rad, or ``None``."""
    @property
    def kick_probability(self) -> float:
        """Chance of a kick per episode."""
    @property
    def kick_magnitude(self) -> tuple[float, float]:
        """Range of the kick force magnitude, N."""
    @property
    def kick_start(self) -> tuple[float, float]:
        """Range of the kick start time, s."""
    @property
    def kick_duration(self) -> float:
        """Kick duration, s."""
    @property
    def param_ranges(self) -> dict[str, tuple[float, float]]:
        """``{field: (low, high)}`` factors on the true plant per episode."""
    @property
    def action_delay(self) -> float:
        """Latency of the command, control periods."""
    @property
    def action_delay_range(self) -> tuple[float, float] | None:
        """Per-episode range ``(low, high)`` of the latency, control periods, or ``None``."""
    @property
    def current_time_constant(self) -> float:
        """Time constant of the current loop, s (0: none)."""
    @property
    def supply_voltage(self) -> float | None:
        """Bus voltage, V, or ``None`` (no voltage limit)."""
    @property
    def supply_voltage_range(self) -> tuple[float, float] | None:
        """Per-episode range ``(low, high)`` of the bus voltage, V, or ``None``."""
    @property
    def winding_resistance(self) -> float:
        """Winding resistance of one motor, ohm."""
    @property
    def backlash(self) -> float:
        """Width of the gear's dead band, rad at the wheel (0: none)."""
    @property
    def backlash_range(self) -> tuple[float, float] | None:
        """Per-episode range ``(low, high)`` of the dead band's width, rad, or ``None``."""
    @property
    def reward_state_weights(self) -> list[float]:
        """Diagonal of Q in the reward, per state component."""
    @property
    def reward_current_weight(self) -> float:
        """R in the reward, per A^2."""
    @property
    def reward_cost_scale(self) -> float:
        """Cost at which the reward reaches 0."""
    @property
    def sensor_period(self) -> int:
        """Control periods per sensor sample."""
    @property
    def sensor_encoder_cpr(self) -> int | None:
        """Wheel encoder counts per wheel revolution, or None."""
    @property
    def sensor_tilt_tau(self) -> float | None:
        """Time constant of the complementary filter, s, or None (IMU off)."""
    @property
    def sensor_gyro_noise(self) -> float:
        """Std of the gyro's white noise per sample, rad/s."""
    @property
    def sensor_gyro_bias_walk(self) -> float:
        """Std of the gyro bias's random walk, rad/s per sqrt(s)."""
    @property
    def sensor_gyro_bias_range(self) -> tuple[float, float] | None:
        """Range ``(low, high)`` of the gyro's bias at reset, rad/s, or None."""
    @property
    def sensor_accel_noise(self) -> float:
        """Std of the accelerometer's tilt noise per sample, rad."""

@final
class Batch:
    """``num_envs`` environments under one :class:`TaskConfig`, stepped by one call.

    Env ``i``'s generator starts seeded with ``i`` (reseed with :meth:`seed`); results do not
    depend on ``num_threads``. Call :meth:`reset` before the first :meth:`step`.

    Args:
        config: the shared task.
        num_envs: number of envs, 1 to :data:`MAX_NUM_ENVS`.
        autoreset: what happens to an env whose episode ended, by the names of Gymnasium's
            ``AutoresetMode`` values: ``"NextStep"`` (the following step resets it and returns
            its first observation, reward 0), ``"SameStep"`` (the ending step also resets it;
            the ending observation and info come back in ``final``), ``"Disabled"`` (reset it
            yourself with a mask).
        num_threads: threads a step may use, 1 to :data:`MAX_NUM_THREADS` (default 1). A process
            forked after a threaded step starts its own threads at its first step.

    A batch runs one call at a time: a call made while another thread's call runs (a
    :meth:`step` releases the GIL) raises ``RuntimeError``. A long :meth:`step` answers
    Ctrl-C with ``KeyboardInterrupt``; it leaves the envs part-way through the step, so the
    next :meth:`step` raises ``RuntimeError`` until every env is reset (or a snapshot restored).

    Raises:
        ValueError: an invalid argument (the message names it).
        MemoryError: the envs could not be allocated.
    """

    def __new__(
        cls,
        config: TaskConfig,
        num_envs: int,
        autoreset: Literal["NextStep", "SameStep", "Disabled"] = "NextStep",
        num_threads: int = ...,
    ) -> Self: ...
    @property
    def num_envs(self) -> int:
        """Number of envs ``N``."""
    @property
    def num_threads(self) -> int:
        """Threads a step may use."""
    @property
    def config(self) -> TaskConfig:
        """The shared task."""
    def seed(self, seeds: Sequence[tuple[int, int]]) -> None:
        """Reseeds env ``index``'s generator with ``seed`` for each ``(index, seed)`` pair (both
        >= 0); the next reset of that env draws from the new stream. Indices are checked
        before any env changes: ``ValueError`` naming ``seed`` for one out of range."""
    def seed_gymnasium(self, seeds: NDArray[np.uint64], mask: NDArray[np.bool_] | None = None) -> None:
        """Reseeds env ``i`` (where ``mask`` is true; every env when ``None``) as
        ``KrangBalanceEnv.reset(seed=seeds[i])`` seeds its own: with the native seed that
        Gymnasium's ``np_random(seeds[i])`` draws (NumPy's ``SeedSequence`` and ``PCG64``,
        reproduced in Rust). ``seeds`` and ``mask`` hold one entry per env (``ValueError``
        naming them otherwise, before any change)."""
    def reset(
        self,
        mask: Sequence[bool] | None = None,
        initial_state: ArrayLike | None = None,
        impulse: tuple[float, float, float] | None = None,
        fix_impulse: bool = False,
        params: KrangParams | None = None,
    ) -> tuple[NDArray[np.float32], _InfoArrays]:
        """Resets the envs where ``mask`` is true (all when ``None``; one entry per env).

        Args:
            mask: which envs to reset.
            initial_state: exact starting state(s): shape (4,) for all envs, or (N, 4), one per
                env; ``None``: drawn from ``initial_state_range``.
            impulse: ``(force_N, start_s, duration_s)`` kick, used only with
                ``fix_impulse=True``.
            fix_impulse: fix the kick to ``impulse`` (``None``: no kick) instead of drawing it.
            params: exact true plant for the reset envs; ``None``: nominal times the drawn
                randomisation factors.

        Returns:
            ``(obs, info)`` for every env (the new ones where reset, the last ones elsewhere):
            ``obs`` the measured states (N, 4) float32, ``info`` the ``_InfoArrays``.
        """
    @staticmethod
    def check_reset(
        num_envs: int,
        mask: Sequence[bool] | None = None,
        initial_state: ArrayLike | None = None,
        impulse: tuple[float, float, float] | None = None,
        fix_impulse: bool = False,
        params: KrangParams | None = None,
    ) -> None:
        """Checks the arguments of :meth:`reset` for a batch of ``num_envs`` envs as it does,
        without a batch and without resetting anything (so that an env can refuse bad options
        before it reseeds).

        Raises:
            ValueError: a value out of range or of the wrong shape (the message names it).
            TypeError: an argument of the wrong type (the message names it).
        """
    def step(
        self, actions: ArrayLike, copy: bool = True
    ) -> tuple[
        NDArray[np.float32],
        NDArray[np.float64],
        NDArray[np.bool_],
        NDArray[np.bool_],
        _InfoArrays,
        tuple[NDArray[np.bool_], NDArray[np.float32], _InfoArrays] | None,
    ]:
        """Steps every env one control period under its commanded current.

        Args:
            actions: commanded currents, A, shape (N,) or (N, 1), finite (saturated to
                ``max_current`` inside).
            copy: ``True``: new arrays. ``False``: the same arrays on every call, overwritten
                by the next step (do not read them from another thread during a step).

        Returns:
            ``(obs, rewards, terminated, truncated, info, final)``: ``obs`` (N, 4) float32,
            ``rewards`` (N,), ``terminated`` and ``truncated`` (N,) bool, ``info`` the
            ``_InfoArrays``, and ``final``: ``None`` unless an env was reset in this step
            under ``"SameStep"`` autoreset, then ``(mask (N,), final_obs (N, 4) float32,
            final_info)`` with the ending observation and info of those envs (zeros elsewhere).

        Raises:
            ValueError: ``actions`` of the wrong shape or non-finite; no env moves then.
            KeyboardInterrupt: Ctrl-C during a long step (many envs times many periods a
                decision); the envs are left part-way, so reset them all before the next step.
            RuntimeError: the last step was interrupted and the envs not reset since, or
                another thread's call on this batch is running.
        """
    def check_actions(self, actions: ArrayLike) -> NDArray[np.float64]:
        """Checks ``actions`` as :meth:`step` does (shape (N,) or (N, 1), numbers, finite)
        without stepping; returns them as float64 (N,).

        Raises:
            ValueError: wrong shape, not numbers, or not finite.
        """
    def step_single(self, action: ArrayLike) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Steps a batch of one like ``gymnasium.Env.step``: ``action`` is one finite current, A,
        shape (1,) (any array of one element, at most 2-D). Returns ``(obs (4,) float32,
        reward, terminated, truncated, info)`` with ``info = {"state": (4,) array, "current": A,
        "force": N, "time": s, "diverged": bool}``.

        Raises:
            ValueError: the batch holds more than one env, or ``action`` is not one finite
                number.
        """
    def state(self, index: int) -> NDArray[np.float64]:
        """True state ``[phi, phidot, x, xdot]`` of env ``index``, (4,). ``IndexError`` out of
        range."""
    def params(self, index: int) -> KrangParams:
        """True plant of env ``index``'s current episode. ``IndexError`` out of range."""
    def impulse(self, index: int) -> tuple[float, float, float] | None:
        """Env ``index``'s kick ``(force_N, start_s, duration_s)``, or ``None``. ``IndexError``
        out of range."""
    def noise_std(self, index: int) -> NDArray[np.float64]:
        """Env ``index``'s noise std per component in its current episode, (4,): the task's
        ``noise_std``, or the one drawn from ``noise_std_range`` at its reset. ``IndexError``
        out of range."""
    def phi_bias(self, index: int) -> float:
        """Env ``index``'s bias on the measured phi in its current episode, rad: the task's
        ``phi_bias``, or the one drawn from ``phi_bias_range`` at its reset. ``IndexError``
        out of range."""
    def action_delay(self, index: int) -> float:
        """Env ``index``'s latency in its current episode, control periods: the task's
        ``action_delay``, or the one drawn from ``action_delay_range`` at its reset.
        ``IndexError`` out of range."""
    def supply_voltage(self, index: int) -> float | None:
        """Env ``index``'s bus voltage in its current episode, V: the task's
        ``supply_voltage``, or the one drawn from ``supply_voltage_range`` at its reset;
        ``None`` without a voltage limit. ``IndexError`` out of range."""
    def backlash(self, index: int) -> float:
        """Env ``index``'s dead band in its current episode, rad: the task's ``backlash``, or
        the one drawn from ``backlash_range`` at its reset; 0 without backlash.
        ``IndexError`` out of range."""
    def gear(self, index: int) -> tuple[float, float, int]:
        """Env ``index``'s gear ``(gap, rotor_rate, contact)``: the gap ``wheel - gear output``,
        rad at the wheel (within ``+-backlash / 2``), the rotor's speed relative to the body,
        rad/s at the wheel, and the wall the wheel rests on (-1 low, +1 high, 0 in the gap);
        ``(0, 0, 0)`` without backlash. ``IndexError`` out of range."""
    def get_state(self) -> bytes:
        """A snapshot of every env (plant, state, clock, kick, measurement errors, random stream) as
        :meth:`set_state` on a batch of the same size and task puts it back, after which it
        continues bit-identically.

        Raises:
            RuntimeError: an interrupted step left the envs part-way (reset them first).
        """
    def set_state(self, state: bytes) -> None:
        """Restores a snapshot of :meth:`get_state`.

        Raises:
            ValueError: a corrupt or foreign snapshot, or one of a batch of another size;
                nothing changes then.
            TypeError: ``state`` is not bytes.
        """
    def __getnewargs_ex__(self) -> tuple[tuple[TaskConfig, int], dict[str, Any]]: ...
    def __getstate__(self) -> bytes: ...
    def __setstate__(self, state: bytes) -> None: ...
    def last_info(self, index: int) -> dict[str, Any]:
        """Env ``index``'s last info ``{"state", "current", "force", "time", "diverged"}``.
        ``IndexError`` out of range."""

# ----------------------------------------------------------------------------------------------
# Rollouts
# ----------------------------------------------------------------------------------------------

@final
class RolloutResult:
    """Results of :func:`rollout` for ``N`` envs and ``R = steps / record_every`` records (not
    constructible from Python)."""

    @property
    def states(self) -> NDArray[np.float64]:
        """True states at steps ``0, every, ..., steps``, (N, R + 1, 4)."""
    @property
    def measured(self) -> NDArray[np.float64]:
        """Measured states the controller saw at steps ``0, every, ...``, (N, R, 4)."""
    @property
    def estimated(self) -> NDArray[np.float64]:
        """The controller's input (the Kalman estimate of ``[phi, phidot]`` where enabled, the
        measurement otherwise), (N, R, 4)."""
    @property
    def currents(self) -> NDArray[np.float64]:
        """Applied currents at the recorded steps, A, (N, R) (0 once an env has fallen)."""
    @property
    def fell(self) -> NDArray[np.bool_]:
        """Whether each env fell (``|phi| > phi_limit``, ``|x| > x_limit``, or diverged physics:
        a state component not finite or beyond 1e30), (N,). A fallen env is held where it
        fell (a diverged one at its last state within bounds)."""
    @property
    def fall_step(self) -> NDArray[np.int64]:
        """The step at which each env fell, or -1, (N,)."""
    @property
    def cost(self) -> NDArray[np.float64]:
        """``integral (s^T Q s + R u^2) dt`` per env until the end or the fall, with the config's
        reward weights, (N,); a diverged period adds nothing, so the cost is always finite."""
    @property
    def record_period(self) -> float:
        """Seconds between records: ``control_period * record_every``."""
    @property
    def t(self) -> NDArray[np.float64]:
        """Times of the state records, s, (R + 1,)."""
    def __repr__(self) -> str: ...

def rollout(
    gains: ArrayLike,
    initial_states: ArrayLike,
    steps: int,
    config: TaskConfig,
    *,
    params: KrangParams | Sequence[KrangParams] | None = None,
    impulse: tuple[float, float, float] | Sequence[tuple[float, float, float] | None] | None = None,
    kalman: bool = False,
    seed: int | None = None,
    record_every: int = ...,
    num_threads: int = ...,
) -> RolloutResult:
    """Closed-loop rollouts of ``u = -K s_hat`` for N envs x ``steps`` control periods, in Rust.

    Each env is stepped exactly as a :class:`Batch` env (saturation, noise, bias, kicks, falls
    from ``config``), so a rollout and an env driven by the same gains agree.

    Args:
        gains: ``K``, shape (4,) for all envs or (N, 4), one per env.
        initial_states: starting states, (4,) (N = 1) or (N, 4); this fixes N.
        steps: control periods, >= 1.
        config: the task.
        params: true plant, one for all envs or one per env; ``None``: drawn from ``config``.
        impulse: kick ``(force_N, start_s, duration_s)`` for all envs, or one (or ``None``) per
            env; ``None``: drawn from ``config`` (no kick unless it has a ``kick``).
        kalman: filter the measured ``[phi, phidot]`` with a :class:`KalmanFilter`
            (``T_s = control_period``, ``Q = 1e-3 I``, ``R = I``) initialised at the first
            measurement.
        seed: env ``i``'s generator is seeded with ``seed + i``, an integer with
            ``0 <= seed`` and ``seed + N - 1 < 2**64``; ``None``: 0.
        record_every: keep every ``record_every``-th step (default 1); must divide ``steps``.
        num_threads: threads, 1 to :data:`MAX_NUM_THREADS` (default 1); results do not depend on it.

    Raises:
        ValueError: an invalid argument (the message names it), e.g. more than
            :data:`MAX_NUM_ENVS` envs or more than 50,000,000 steps.
        MemoryError: the recorded arrays could not be allocated.
        KeyboardInterrupt: Ctrl-C during the call (it stops within milliseconds).
    """

def episode_cost(
    config: TaskConfig,
    states: ArrayLike,
    currents: ArrayLike,
    counted: ArrayLike,
    cost: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """The episode costs of N envs after K more control periods: to each env's cost so far, the
    ``T_s (s^T Q s + R u^2)`` of each of its counted periods, with ``config``'s reward weights,
    added in time order as :func:`rollout` adds them, so that an episode costed chunk by chunk
    has the cost a rollout of it reports, bit for bit.

    Args:
        config: the task (its control period and reward weights).
        states: the true states at the periods' ends, (K, N, 4).
        currents: the currents applied over the periods, A, (K, N).
        counted: which periods cost, (K, N) bools: those during which the env's episode ran
            and its physics did not diverge.
        cost: the episodes' costs so far, (N,); ``None``: zeros.

    Returns:
        The costs, a new (N,) array.

    Raises:
        ValueError: arrays of shapes that do not fit together, or a value that is not finite.
    """

def _simulation_from_parts(
    t: NDArray[np.float64],
    states: NDArray[np.float64],
    currents: NDArray[np.float64],
    forces: NDArray[np.float64],
    diverged: bool,
) -> Simulation:
    """A :class:`Simulation` from the parts its ``__reduce__`` gives (for unpickling): ``t``
    (n + 1,), ``states`` (n + 1, 4), ``currents`` and ``forces`` (n,), float64."""

def _rollout_result_from_parts(
    states: NDArray[np.float64],
    measured: NDArray[np.float64],
    estimated: NDArray[np.float64],
    currents: NDArray[np.float64],
    fell: NDArray[np.bool_],
    fall_step: NDArray[np.int64],
    cost: NDArray[np.float64],
    record_period: float,
) -> RolloutResult:
    """A :class:`RolloutResult` from the parts its ``__reduce__`` gives (for unpickling)."""
