"""Named, seeded test scenarios: one per study of the report's section 4, and sweeps of the
gaps between the report's model and a real robot (latency, the motor's supply, sensors).

A :class:`Scenario` fixes everything about an evaluation episode except the policy: the task
(keyword arguments of :class:`krang_env.envs.KrangBalanceEnv`), the reset options (a fixed
initial state, a fixed impulse, a fixed true plant), the duration, an optional observation
filter run by the harness, and optional changes to LQR-type policies that reproduce the
report's controller for that study. :func:`krang_env.evaluation.evaluate` runs them::

    from krang_env.evaluation import scenarios
    scenarios.names("4.3")              # ['impulse_500N_saturated', ...]
    s = scenarios.get("impulse_9000N_saturated")
    env = s.make_env(num_envs=8)        # native vector env, autoreset disabled
    obs, info = env.reset(seed=0, options=s.episode_options(0, 8))

Every episode of a scenario is its own: the study's variable (the kick's force, the tilt, the
plant, the bias, the noise level, the period) stays at its value, and the nuisance variables
around it are drawn per episode under the episode's seed (:class:`Nuisance`: a small box
around the start state, the kick's start time and sign, the noise realisation), so that no two
episodes of a scenario are copies and an interval over them means something.
``docs/scenarios.md`` states every range.

Conventions:

* Angles are in rad (the names and descriptions use degrees).
* The report zeroes the gain on ``x`` from section 4.2 on ("we are not interested in
  controlling the position"), so every study scenario sets ``position_control=False`` in
  ``policy_overrides`` except the 4.8.4 ``*_position_control`` variants, which set it back to
  ``True`` (the report's Figure 17). ``nominal`` asks for no override: it tests the policy as
  given.
* The 4.2 (unsaturated) scenarios lift the limit in both places: the env (``max_current=None``)
  and the policy (``max_current=None`` override; :class:`krang_env.control.policies.LQRPolicy` clips at
  50 A by default).
* The 4.4 scenarios change the env's control period only: the policy keeps the gains it was
  designed with (2 ms by default), as in the report, which holds the gains and slows the loop.
* The 4.8.1–4.8.3 scenarios keep the nominal plant and hand LQR-type policies a wrong model
  (``model_params``). A policy without ``with_overrides`` (e.g. a learned one) has no model to
  get wrong: for it they are the nominal 2000 N test, and the result says the override was not
  applicable. The matching test for such a policy moves the error to the plant instead:
  :func:`as_plant_error` turns "the model's ``m`` is ``r`` times the truth" into "the true ``m``
  is ``1/r`` times the nominal one the policy was designed (or trained) for".
"""

# Why one long file: it is the catalogue, one table of every scenario the suite can run; a
# scenario is easiest to find, and to compare with its neighbours, in one place.

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np
from numpy.typing import NDArray

from krang_env._core import KrangParams, TaskConfig
from krang_env.envs.gymnasium_compat import AutoresetMode
from krang_env.envs.registration import REALISTIC_IMU
from krang_env.envs.task import TASK_ARGUMENTS
from krang_env.envs.vector import KrangBalanceVectorEnv

__all__ = [
    "NO_NUISANCE",
    "Nuisance",
    "OBSERVATION_FILTERS",
    "REALISM_SECTIONS",
    "SCENARIOS",
    "STUDIES",
    "Scenario",
    "as_plant_error",
    "get",
    "markdown_table",
    "names",
]

#: Observation filters the harness knows: ``"kalman"`` runs a
#: :class:`krang_env._core.KalmanBank` (eq. 28: ``T_s`` = the scenario's control period,
#: ``Q = 1e-3 I``, ``R = I``) on the measured ``[phi, phidot]`` before ``predict``.
OBSERVATION_FILTERS = ("kalman",)

#: Section -> the study's title in the report.
STUDIES: dict[str, str] = {
    "4": "The registered task",
    "4.2": "Response to impulsive forces (no current limit)",
    "4.3": "Saturation of the current at 50 A",
    "4.4": "Discretisation: the control period",
    "4.7": "Region of attraction: the initial tilt",
    "4.8.1": "Modelling error in m",
    "4.8.2": "Modelling error in I",
    "4.8.3": "Modelling error in l",
    "4.8.4": "Modelling error in the COM (bias on phi)",
    "4.9": "Noise in the measured phi",
    "4.9.1": "Kalman filtering of the noisy phi",
    "latency": "Beyond the report: latency of the command",
    "motor": "Beyond the report: the motor drive's supply voltage",
    "sensors": "Beyond the report: encoders, gyro and sensor rate",
    "backlash": "Beyond the report: backlash in the gear",
}

#: The beyond-the-report sections (a robot's gaps to the report's model, docs/realism.md); the
#: others are the report's section 4.
REALISM_SECTIONS = ("latency", "motor", "sensors", "backlash")


#: Half-widths of the box around a study's start state that each episode's start is drawn from
#: (phi rad, phidot rad/s, x m, xdot m/s): a tenth of the nominal task's ±0.05 rad start tilt,
#: and rates and a position of the size that a robot "at rest" shows; small enough that no
#: study's outcome hinges on it, large enough that no two episodes are the same.
START_BOX = (0.005, 0.02, 0.02, 0.02)

#: Uniform range of the start time of a study's kick, s: over 0.5 s the kick lands at every
#: phase of every control period the studies use up to 500 ms, instead of on the grid at t = 0.
KICK_WINDOW = (0.0, 0.5)

#: The stream of the nuisance draws: the episode seed selects the episode, this constant keeps
#: the draws apart from every other use of the seed (the core's own generator is seeded from
#: the same number through NumPy's SeedSequence, with no such key).
_NUISANCE_STREAM = 0x6B72616E67

_TASK_KWARGS = frozenset(TASK_ARGUMENTS)
#: The task's defaults, as the core sets them.
_TASK_DEFAULTS = TaskConfig.defaults()
_RESET_KEYS = frozenset({"initial_state", "impulse", "params"})


@dataclass(frozen=True)
class Nuisance:
    """What changes from one episode of a scenario to the next, around the study's values.

    Attributes:
        start_box: half-widths of the uniform box around the scenario's start state
            (``reset_options["initial_state"]``, rest by default) that each episode's start is
            drawn from: ``(phi rad, phidot rad/s, x m, xdot m/s)``. A component that is the
            study's variable (the tilt of section 4.7) has half-width 0.
        mirror_start: the start's centre is mirrored, ``s -> -s``, with probability 1/2 (the
            tilt studies: a tilt forward and one backward are the same study).
        kick_window: uniform range of the start time of the scenario's kick, s (its force and
            duration stay the study's); the kick's sign is drawn at random. ``None``: the kick,
            if any, is applied as ``reset_options["impulse"]`` gives it.

    The start is drawn in NumPy from ``SeedSequence([stream, episode_seed])``, one generator
    per episode, so an episode's start does not depend on how many episodes run beside it;
    the kick's time and sign are the core's own per-episode kick draw (the task's
    ``kick_start`` range, a single ``kick_magnitude``), seeded by the episode's seed like the
    noise realisation, so that every front end gets them bit for bit.
    """

    start_box: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    mirror_start: bool = False
    kick_window: Optional[tuple[float, float]] = None

    def __post_init__(self) -> None:
        box = tuple(float(v) for v in self.start_box)
        if len(box) != 4 or not all(math.isfinite(v) and v >= 0.0 for v in box):
            raise ValueError(f"start_box must be 4 finite half-widths >= 0, got {self.start_box!r}")
        object.__setattr__(self, "start_box", box)
        if self.kick_window is not None:
            low, high = (float(v) for v in self.kick_window)
            if not (math.isfinite(low) and math.isfinite(high) and 0.0 <= low <= high):
                raise ValueError(f"kick_window must be (low, high) s with 0 <= low <= high, got {self.kick_window!r}")
            object.__setattr__(self, "kick_window", (low, high))

    @property
    def varies(self) -> bool:
        """Whether anything is drawn per episode."""
        return any(self.start_box) or self.mirror_start or self.kick_window is not None


#: A scenario whose episodes take the task's own draws only (``nominal``).
NO_NUISANCE = Nuisance()


@dataclass(frozen=True)
class Scenario:
    """One evaluation condition (immutable; derive variants with ``dataclasses.replace``).

    Attributes:
        name: registry key, e.g. ``"impulse_2000N_saturated"``.
        section: the report's section, e.g. ``"4.3"``.
        description: what it tests, one sentence.
        env_kwargs: task keyword arguments of :class:`krang_env.envs.KrangBalanceEnv`
            (``control_period``, ``max_current``, ``noise_std``, ``phi_bias``, ...).
        reset_options: ``reset(options=...)`` of every episode: ``initial_state``
            ``[phi, phidot, x, xdot]``, ``impulse`` ``(force_N, start_s, duration_s)`` or
            ``None`` (no kick), ``params`` (the true plant). Left out, they are drawn from the
            task, seeded.
        duration: episode length, s; ``max_episode_steps = round(duration / control_period)``.
        observation_filter: ``None`` or ``"kalman"`` (see :data:`OBSERVATION_FILTERS`): the
            harness filters the observation before ``predict``, which turns LQR into LQG and
            works for any policy. Policies that filter themselves
            (``filters_observations = True``, e.g. :class:`krang_env.control.policies.LQGPolicy`) are
            not filtered twice.
        policy_overrides: constructor arguments the harness passes to
            ``policy.with_overrides(**policy_overrides)`` for policies that have that method
            (LQR-type); other policies run unchanged and the result records it.
        seed: offset added to the evaluation seed: episode ``i`` is seeded with
            ``seed + scenario.seed + i``.
        nuisance: what is drawn per episode around the study's values (:class:`Nuisance`);
            :meth:`episode_options` and :meth:`make_env` apply it.
    """

    name: str
    section: str
    description: str
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    reset_options: Mapping[str, Any] = field(default_factory=dict)
    duration: float = 10.0
    observation_filter: Optional[str] = None
    policy_overrides: Mapping[str, Any] = field(default_factory=dict)
    seed: int = 0
    nuisance: Nuisance = NO_NUISANCE

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name must be a non-empty string, got {self.name!r}")
        unknown = set(self.env_kwargs) - _TASK_KWARGS
        if unknown:
            raise ValueError(f"env_kwargs: unknown task arguments {sorted(unknown)}; valid: {sorted(_TASK_KWARGS)}")
        unknown = set(self.reset_options) - _RESET_KEYS
        if unknown:
            raise ValueError(f"reset_options: unknown keys {sorted(unknown)}; valid: {sorted(_RESET_KEYS)}")
        if not (isinstance(self.duration, (int, float)) and math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration must be finite and > 0 s, got {self.duration!r}")
        if self.observation_filter is not None and self.observation_filter not in OBSERVATION_FILTERS:
            raise ValueError(
                f"observation_filter must be None or one of {OBSERVATION_FILTERS}, got {self.observation_filter!r}"
            )
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        if not isinstance(self.nuisance, Nuisance):
            raise TypeError(f"nuisance must be a Nuisance, got {type(self.nuisance).__name__}")
        if self.nuisance.kick_window is not None and self.reset_options.get("impulse") is None:
            raise ValueError("nuisance.kick_window needs a kick: reset_options['impulse'] is missing")
        # Own copies, so that changing the caller's dicts later changes nothing here.
        for name in ("env_kwargs", "reset_options", "policy_overrides"):
            object.__setattr__(self, name, dict(getattr(self, name)))
        if self.max_episode_steps < 1:
            raise ValueError(f"duration {self.duration} s is shorter than one control period")

    def __hash__(self) -> int:
        return hash(self.name)

    @property
    def control_period(self) -> float:
        """The env's control period, s."""
        return float(self.env_kwargs.get("control_period", _TASK_DEFAULTS["control_period"]))

    @property
    def max_current(self) -> Optional[float]:
        """The env's current limit, A, or ``None``."""
        return self.env_kwargs.get("max_current", _TASK_DEFAULTS["max_current"])

    @property
    def max_episode_steps(self) -> int:
        """``round(duration / control_period)``."""
        return int(round(self.duration / self.control_period))

    @property
    def episode_env_kwargs(self) -> dict[str, Any]:
        """The task keywords of this scenario's episodes: :attr:`env_kwargs`, and with a
        ``kick_window`` the study's kick as the task's kick draw (its force, its duration, a
        start in the window, a random sign)."""
        kwargs = dict(self.env_kwargs)
        window = self.nuisance.kick_window
        if window is not None:
            force, _, duration = self.reset_options["impulse"]
            kwargs.update(
                kick_probability=1.0,
                kick_magnitude=(float(force), float(force)),
                kick_start=window,
                kick_duration=float(duration),
            )
        return kwargs

    def initial_states(self, seeds: Sequence[int]) -> NDArray[np.float64]:
        """The start states ``(len(seeds), 4)`` of the episodes with these seeds: the
        scenario's start (rest by default), mirrored and boxed as :attr:`nuisance` says."""
        centre = np.asarray(self.reset_options.get("initial_state", (0.0, 0.0, 0.0, 0.0)), dtype=np.float64)
        box = np.asarray(self.nuisance.start_box)
        out = np.empty((len(seeds), 4))
        for i, seed in enumerate(seeds):
            rng = np.random.default_rng(np.random.SeedSequence([_NUISANCE_STREAM, int(seed)]))
            sign = -1.0 if self.nuisance.mirror_start and rng.random() < 0.5 else 1.0
            out[i] = sign * centre + rng.uniform(-box, box)
        return out

    def episode_options(self, first_seed: int, num_envs: int) -> Optional[dict[str, Any]]:
        """``reset(seed=first_seed, options=...)`` of :meth:`make_env`'s envs for the
        episodes seeded ``first_seed + i``: per-episode starts, the study's true plant, and
        the study's kick unless the task draws it (``None``: the task draws everything)."""
        if not self.nuisance.varies:
            return dict(self.reset_options) or None
        options = {k: v for k, v in self.reset_options.items() if k != "initial_state"}
        if self.nuisance.kick_window is not None:
            options.pop("impulse", None)
        options["initial_state"] = self.initial_states(range(first_seed, first_seed + num_envs))
        return options

    def make_env(self, num_envs: int = 1, *, num_threads: Optional[int] = None, **kwargs: Any) -> KrangBalanceVectorEnv:
        """The native vector env of this scenario: ``num_envs`` envs, autoreset disabled,
        truncated after :attr:`max_episode_steps`, with the task of
        :attr:`episode_env_kwargs`. Reset it with
        ``reset(seed=s, options=scenario.episode_options(s, num_envs))``. ``kwargs`` go to the
        env (e.g. ``render_mode``)."""
        return KrangBalanceVectorEnv(
            num_envs,
            max_episode_steps=self.max_episode_steps,
            autoreset_mode=AutoresetMode.DISABLED,
            num_threads=num_threads,
            **{**self.episode_env_kwargs, **kwargs},
        )


def _deg(value: float) -> str:
    return f"{value:g}deg"


def _build() -> dict[str, Scenario]:
    nominal = KrangParams()
    zero = (0.0, 0.0, 0.0, 0.0)
    still = {"kick_probability": 0.0}
    no_x = {"position_control": False}
    kicked = Nuisance(START_BOX, kick_window=KICK_WINDOW)
    boxed = Nuisance(START_BOX)
    tilted = Nuisance((0.0, *START_BOX[1:]), mirror_start=True)
    out: list[Scenario] = [
        Scenario(
            "nominal",
            "4",
            "KrangBalance-v0 as registered: start tilt uniform in ±0.05 rad, one kick of up to "
            "2000 N at 1–8 s, 50 A limit, exact sensors; the policy as given.",
        )
    ]
    # 4.2 / 4.3: a kick of F over the first 0.1 s from rest, without and with the 50 A limit.
    for saturated in (False, True):
        for force in (500, 2000, 3000, 9000):
            env = dict(still) if saturated else {**still, "max_current": None}
            overrides = dict(no_x) if saturated else {**no_x, "max_current": None}
            limit = "the 50 A limit" if saturated else "no current limit"
            out.append(
                Scenario(
                    f"impulse_{force}N" + ("_saturated" if saturated else ""),
                    "4.3" if saturated else "4.2",
                    f"{force} N on the COM over 0.1 s, either sign, starting at 0–0.5 s near rest, {limit}, "
                    "no position control.",
                    env_kwargs=env,
                    reset_options={"initial_state": zero, "impulse": (float(force), 0.0, 0.1)},
                    policy_overrides=overrides,
                    nuisance=kicked,
                )
            )
    # 4.4: the 2000 N kick with the loop run at T_s (gains unchanged).
    for ms in (2, 10, 50, 100, 200, 300, 500):
        out.append(
            Scenario(
                f"period_{ms}ms",
                "4.4",
                f"The 2000 N, 0.1 s kick (either sign, at 0–0.5 s) near rest with the current held {ms} ms "
                "(gains as designed), "
                "50 A limit, no position control.",
                env_kwargs={**still, "control_period": ms / 1000.0},
                reset_options={"initial_state": zero, "impulse": (2000.0, 0.0, 0.1)},
                policy_overrides=dict(no_x),
                nuisance=kicked,
            )
        )
    # 4.7: the initial tilt.
    deg: float  # whole degrees here, fractions for the biases below
    for deg in (5, 10, 15, 20, 25):
        out.append(
            Scenario(
                f"tilt_{_deg(deg)}",
                "4.7",
                f"Start tilted {deg}° forward or backward, rates near 0 (no kick), 50 A limit, no position control.",
                env_kwargs=dict(still),
                reset_options={"initial_state": (math.radians(deg), 0.0, 0.0, 0.0), "impulse": None},
                policy_overrides=dict(no_x),
                nuisance=tilted,
            )
        )
    # 4.8.1-4.8.3: gains from a model with m, I or l at a fraction of the truth.
    for section, fieldname, label in (
        ("4.8.1", "body_mass", "m"),
        ("4.8.2", "body_inertia", "I"),
        ("4.8.3", "com_height", "l"),
    ):
        truth = getattr(nominal, fieldname)
        for pct in (20, 60, 100, 140, 180):
            model = nominal.replace(**{fieldname: truth * pct / 100.0})
            out.append(
                Scenario(
                    f"model_{fieldname}_{pct}pct",
                    section,
                    f"Gains computed with {label} at {pct} % of the truth ({truth * pct / 100.0:g} vs {truth:g}); "
                    "nominal plant, the 2000 N, 0.1 s kick (either sign, at 0–0.5 s) near rest, no position control.",
                    env_kwargs=dict(still),
                    reset_options={"initial_state": zero, "impulse": (2000.0, 0.0, 0.1), "params": nominal},
                    policy_overrides={**no_x, "model_params": model},
                    nuisance=kicked,
                )
            )
    # 4.8.4: a constant bias on the measured phi, from rest, with and without the x gain.
    for deg in (0.5, 1, 2, 5):
        for position in (False, True):
            out.append(
                Scenario(
                    f"com_bias_{_deg(deg)}" + ("_position_control" if position else ""),
                    "4.8.4",
                    f"The measured phi is {deg}° off (COM misestimated), near rest, no kick, "
                    + (
                        "with position control (Fig. 17): x settles."
                        if position
                        else "no position control (Fig. 16): x drifts."
                    ),
                    env_kwargs={**still, "phi_bias": math.radians(deg)},
                    reset_options={"initial_state": zero, "impulse": None},
                    duration=20.0,
                    policy_overrides={"position_control": position},
                    nuisance=boxed,
                )
            )
    # 4.9 / 4.9.1: Gaussian noise on the measured phi, raw and Kalman-filtered.
    for kalman in (False, True):
        for deg in (2, 5, 20):
            out.append(
                Scenario(
                    f"noise_{_deg(deg)}" + ("_kalman" if kalman else ""),
                    "4.9.1" if kalman else "4.9",
                    f"Gaussian noise of std {deg}° on the measured phi, a 500 N, 0.1 s kick (either sign, at 0–0.5 s) "
                    "near rest, "
                    "no position control"
                    + ("; phi/phidot Kalman-filtered (eq. 28)." if kalman else "; raw measurements."),
                    env_kwargs={**still, "noise_std": (math.radians(deg), 0.0, 0.0, 0.0)},
                    reset_options={"initial_state": zero, "impulse": (500.0, 0.0, 0.1)},
                    duration=20.0,
                    observation_filter="kalman" if kalman else None,
                    policy_overrides=dict(no_x),
                    nuisance=kicked,
                )
            )
    out.extend(_realism(kicked, still, no_x, zero))
    registry = {s.name: s for s in out}
    assert len(registry) == len(out), "duplicate scenario names"
    return registry


def _realism(kicked: Nuisance, still: dict, no_x: dict, zero: tuple) -> list[Scenario]:
    """The beyond-the-report sweeps, posed as section 4.4 poses the control period: the 2000 N,
    0.1 s kick (either sign, at 0–0.5 s) near rest, 50 A limit, no position control, one option
    swept. Each sweep reaches past where the designed references break (docs/realism.md)."""
    setting = "the 2000 N, 0.1 s kick (either sign, at 0–0.5 s) near rest, 50 A limit, no position control."

    def swept(name: str, section: str, what: str, option: Mapping[str, Any]) -> Scenario:
        return Scenario(
            name,
            section,
            f"{what}; {setting}",
            env_kwargs={**still, **option},
            reset_options={"initial_state": zero, "impulse": (2000.0, 0.0, 0.1)},
            policy_overrides=dict(no_x),
            nuisance=kicked,
        )

    # Latency: the command acts d periods of 2 ms late (the report's "beyond 200 ms" finding is
    # a one-period delay of a slow loop; here the loop stays at 2 ms and the delay grows).
    out = [
        swept(
            f"latency_{2 * d}ms",
            "latency",
            f"The command applied {2 * d} ms ({d} periods) late",
            {"action_delay": float(d)},
        )
        for d in (1, 10, 25, 50, 100, 150)
    ]
    # Motor: the 0.3 ms current loop on a bus of V volts, the back-EMF bounding the current.
    out += [
        swept(
            f"supply_{v}V",
            "motor",
            f"A {v} V bus (0.3 Ω windings, back-EMF) behind a 0.3 ms current loop",
            {"supply_voltage": float(v), "current_time_constant": 3e-4},
        )
        for v in (24, 12, 6, 5)
    ]
    # Sensors: coarse wheel encoders, the realistic IMU and noisier gyros, a slow sensor rate.
    out += [
        swept(
            f"encoder_{cpr}cpr",
            "sensors",
            f"x and xdot from wheel encoders of {cpr} counts per revolution",
            {"sensor_encoder_cpr": cpr},
        )
        for cpr in (64, 4)
    ]
    gyros = (("imu_realistic", REALISTIC_IMU["sensor_gyro_noise"]),) + tuple(
        (f"imu_gyro_noise_{deg}deg_s", math.radians(deg)) for deg in (30, 60)
    )
    out += [
        swept(
            name,
            "sensors",
            f"phi and phidot from the IMU of KrangBalanceRealistic-v0 (gyro noise {math.degrees(gyro):.2g}°/s per "
            "sample, bias and its walk, 0.5 s complementary filter)",
            {**REALISTIC_IMU, "sensor_gyro_noise": gyro},
        )
        for name, gyro in gyros
    ]
    out += [
        swept(
            f"sensor_period_{2 * p}ms",
            "sensors",
            f"Every sensor sampled every {2 * p} ms (held in between), the loop at 2 ms",
            {"sensor_period": p},
        )
        for p in (50, 100, 250)
    ]
    # Backlash: a dead band of w between the gear and the wheel, up to the largest accepted.
    out += [
        swept(
            f"backlash_{_deg(deg)}",
            "backlash",
            f"A dead band of {deg}° at the wheel between the gear and the wheel",
            {"backlash": math.radians(deg)},
        )
        for deg in (0.5, 1, 2, 5)
    ]
    return out


#: Every scenario, by name, in the report's order.
SCENARIOS: dict[str, Scenario] = _build()


def get(name: str) -> Scenario:
    """The scenario called ``name``.

    Raises:
        KeyError: no such scenario (the message suggests close names).
    """
    try:
        return SCENARIOS[name]
    except KeyError:
        close = difflib.get_close_matches(str(name), SCENARIOS, n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else "; see krang_env.evaluation.scenarios.names()"
        raise KeyError(f"unknown scenario {name!r}{hint}") from None


def names(group: Optional[str] = None) -> list[str]:
    """Scenario names in registry order; with ``group`` (a section, e.g. ``"4.8"``), those of
    that section and its subsections (``"4.8"`` gives 4.8.1–4.8.4; ``"4"`` gives the report's
    studies; ``"latency"``, ``"motor"``, ``"sensors"`` and ``"backlash"`` the sweeps beyond the
    report).

    Raises:
        KeyError: a group that matches no scenario.
    """
    if group is None:
        return list(SCENARIOS)
    group = str(group).rstrip(".")
    found = [n for n, s in SCENARIOS.items() if s.section == group or s.section.startswith(group + ".")]
    if not found:
        raise KeyError(f"no scenario in section {group!r}; sections: {sorted({s.section for s in SCENARIOS.values()})}")
    return found


def as_plant_error(scenario: Scenario) -> Scenario:
    """The plant-side twin of a modelling-error scenario, for policies without a model.

    In a ``model_*`` scenario the controller's model differs from the true plant by a factor
    ``r`` in one parameter (model = ``r`` x truth). A learned policy's "model" is the nominal
    plant it was trained on, so the same relative error arises when the truth is ``1/r`` times
    nominal: the twin drops ``model_params`` from the overrides and sets the true plant's field
    to ``nominal**2 / model``. (For an LQR policy the twin is not identical to the original:
    the relative error is the same, the absolute plant differs.)

    Raises:
        ValueError: ``scenario`` has no ``model_params`` override.
    """
    model = scenario.policy_overrides.get("model_params")
    if model is None:
        raise ValueError(f"scenario {scenario.name!r} has no model_params override")
    nominal = scenario.reset_options.get("params") or KrangParams()
    changes = {
        f: getattr(nominal, f) ** 2 / getattr(model, f)
        for f in KrangParams.fields
        if getattr(model, f) != getattr(nominal, f)
    }
    plant = nominal.replace(**changes)
    described = ", ".join(f"{f} = {v:g}" for f, v in changes.items())
    overrides = {k: v for k, v in scenario.policy_overrides.items() if k != "model_params"}
    return dataclasses.replace(
        scenario,
        name=f"{scenario.name}_as_plant",
        description=f"The plant-side twin of {scenario.name}: nominal policy, true {described or 'plant nominal'}.",
        reset_options={**scenario.reset_options, "params": plant},
        policy_overrides=overrides,
    )


def _describe_nuisance(scenario: Scenario) -> str:
    nuisance = scenario.nuisance
    if not nuisance.varies:
        return "the task's own draws" if not scenario.reset_options else "—"
    parts = []
    if any(nuisance.start_box):
        names = ("φ", "φ̇", "x", "ẋ")
        parts.append("start " + ", ".join(f"{n} ±{w:g}" for n, w in zip(names, nuisance.start_box) if w))
    if nuisance.mirror_start:
        parts.append("sign of the start")
    if nuisance.kick_window is not None:
        low, high = nuisance.kick_window
        parts.append(f"kick start U({low:g}, {high:g}) s and sign")
    return "; ".join(parts)


def markdown_table(scenarios: Optional[Mapping[str, Scenario]] = None) -> str:
    """A markdown table of the scenarios: name, section, duration, filter, what it tests."""
    scenarios = SCENARIOS if scenarios is None else scenarios
    lines = [
        "| Scenario | Section | Duration | Filter | Policy overrides | Drawn per episode | What it tests |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in scenarios.values():
        overrides = ", ".join(
            f"{k}=" + ("(model)" if k == "model_params" else repr(v)) for k, v in s.policy_overrides.items()
        )
        lines.append(
            f"| `{s.name}` | {s.section} | {s.duration:g} s | {s.observation_filter or '—'} | "
            f"{overrides or '—'} | {_describe_nuisance(s)} | {s.description} |"
        )
    return "\n".join(lines)
