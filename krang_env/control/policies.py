"""Reference controllers with Stable-Baselines3's ``predict()`` interface: LQR, LQR + Kalman,
fixed gains and constrained MPC.

All are linear state feedback ``u = -K s`` (report section 4.2), clipped to the current limit
(section 4.3). :class:`LQGPolicy` feeds the gains a Kalman estimate of ``[phi, phidot]``
(section 4.9.1, eq. 28) instead of the raw measurement; :class:`GainPolicy` takes ``K`` as
given instead of computing it from weights (e.g. gains found by :mod:`krang_env.control.tune`).
:class:`MPCPolicy` is the saturation-aware reference: linear MPC with the current limit as a
hard constraint, equal to LQR wherever no constraint is active.

Any of them drops in wherever an SB3 model is expected (``evaluate_policy``,
:func:`krang_env.evaluation.evaluate`, a hand-written loop)::

    import gymnasium as gym
    from krang_env.control.policies import LQRPolicy

    env = gym.make("KrangBalance-v0")
    policy = LQRPolicy()
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs)          # (1,) float32, A

Conventions: observations are ``[phi, phidot, x, xdot]`` (rad, rad/s, m, m/s), one of shape
(4,) or a batch of shape (N, 4); actions are motor currents in A, shape (1,) or (N, 1),
float32.
"""

# Why one long file: LQR, fixed gains, LQG and MPC share one linear-feedback base (gains,
# current limit, observation checks, overrides); each policy on its own is short.

from __future__ import annotations

from typing import Any, Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray

from krang_env._core import (
    DEFAULT_CONTROL_PERIOD,
    DEFAULT_MAX_CURRENT,
    MPC,
    KrangParams,
    TaskConfig,
    discretize,
    dlqr,
    linearize,
    lqr,
)
from krang_env.checks import flag, real_array
from krang_env.control.kalman import KalmanObservationFilter

__all__ = [
    "GainPolicy",
    "LQGPolicy",
    "LQRPolicy",
    "MPCPolicy",
]


def _weights(name: str, value: Optional[ArrayLike], size: int) -> NDArray[np.float64]:
    if value is None:
        return np.eye(size)
    matrix = np.atleast_2d(real_array(name, value))
    if matrix.shape != (size, size):
        raise ValueError(f"{name} must have shape ({size}, {size}), got {np.shape(value)}")
    if not np.all(np.isfinite(matrix)):
        raise ValueError(f"{name} must be finite")
    return matrix


def _params(name: str, value: Any) -> Optional[KrangParams]:
    if value is not None and not isinstance(value, KrangParams):
        raise TypeError(f"{name} must be a KrangParams or None, got {type(value).__name__}")
    return value


class _LinearFeedback:
    """What the linear policies share: ``u = -gains . obs`` clipped to ``±max_current``, SB3's
    ``predict``, and ``with_overrides`` over the constructor arguments kept in
    ``_init_kwargs``. Subclasses set ``gains``, ``K``, ``max_current`` and ``_init_kwargs``."""

    #: Whether the policy filters its observations itself (the evaluation harness then
    #: leaves a scenario's Kalman filter off).
    filters_observations = False

    gains: NDArray[np.float64]
    K: NDArray[np.float64]
    max_current: Optional[float]
    _init_kwargs: dict[str, Any]

    def with_overrides(self, **overrides: Any) -> _LinearFeedback:
        """A new policy of the same class with some constructor arguments changed (e.g.
        ``position_control=False``, or ``model_params=...`` for :class:`LQRPolicy`); ``self``
        is unchanged. The evaluation harness applies a scenario's ``policy_overrides``
        through this.

        Raises:
            TypeError: an argument the constructor does not take.
        """
        unknown = set(overrides) - set(self._init_kwargs)
        if unknown:
            raise TypeError(
                f"{type(self).__name__}.with_overrides got unknown arguments {sorted(unknown)}; "
                f"valid: {sorted(self._init_kwargs)}"
            )
        return type(self)(**{**self._init_kwargs, **overrides})

    def _observations(self, observation: Any) -> tuple[NDArray[np.float64], bool]:
        obs = real_array("observation", observation)
        single = obs.ndim == 1
        if obs.shape != (4,) and not (obs.ndim == 2 and obs.shape[1] == 4 and obs.shape[0] >= 1):
            raise ValueError(
                f"observation must have shape (4,) or (N, 4) ([phi, phidot, x, xdot] per env), got {obs.shape}"
            )
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation must be finite")
        return obs.reshape(-1, 4), single

    def _currents(self, states: NDArray[np.float64], single: bool) -> NDArray[np.float32]:
        u = 0.0 - states @ self.gains  # 0.0 - ...: no -0.0 for a zero state
        if self.max_current is not None:
            u = np.clip(u, -self.max_current, self.max_current)
        actions = u.astype(np.float32).reshape(-1, 1)
        return actions[0] if single else actions

    def predict(
        self,
        observation: ArrayLike,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """SB3's ``predict``: the currents for one observation (4,) -> (1,) or a batch
        (N, 4) -> (N, 1), float32, A. ``state`` is returned unchanged (the policy has no
        memory); ``episode_start`` and ``deterministic`` are accepted and ignored.

        Raises:
            ValueError: ``observation`` of the wrong shape or not finite.
        """
        obs, single = self._observations(observation)
        return self._currents(obs, single), state

    def __call__(self, observation: ArrayLike) -> NDArray[np.float32]:
        """``predict(observation)[0]``."""
        return self.predict(observation)[0]

    def _describe(self) -> list[str]:
        return [f"gains={np.array2string(self.gains, precision=4, separator=', ')}"]

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(self._describe())})"


def _frozen_gains(gains: NDArray[np.float64], position_control: bool) -> NDArray[np.float64]:
    """``gains`` as a read-only (1, 4) matrix, with the x gain zeroed without position control."""
    K = np.array(gains, dtype=np.float64).reshape(1, 4)
    if not position_control:
        K[0, 2] = 0.0
    K.flags.writeable = False
    return K


def _design_model(params: Optional[KrangParams], model_params: Optional[KrangParams]) -> KrangParams:
    """The plant a design is computed from: ``model_params`` (a possibly wrong model), else
    ``params``, else the report's values."""
    if model_params is not None:
        return model_params
    return params if params is not None else KrangParams()


class LQRPolicy(_LinearFeedback):
    """Linear-quadratic regulator on the measured state: ``u = -K obs``, clipped to
    ``±max_current``.

    Args:
        params: the plant the policy is meant for (``None``: the report's values). The gains
            are computed from it unless ``model_params`` is given.
        Q: state weight, (4, 4); default the identity (section 4.2).
        R: current weight, a number or (1, 1); default 1.
        control_period: the period, s, the discrete design assumes (zero-order hold); 2 ms by
            default, the robot's (section 4.4). Ignored when ``discrete=False``.
        discrete: ``True``: ``K = dlqr(*discretize(*linearize(model), control_period), Q, R)``,
            the optimum for a current held over each period; ``False``:
            ``K = lqr(*linearize(model), Q, R)``, the continuous design the report uses
            (``K = [-225.8715, -70.5301, -1.0000, -7.8310]``). At 2 ms they differ by < 0.5 %.
        position_control: ``False`` zeroes the gain on ``x`` (section 4.2: "we are not
            interested in controlling the position"), so the robot balances and stops but does
            not return to ``x = 0``.
        model_params: the (possibly wrong) model the gains are computed from, for the
            modelling-error studies of section 4.8: the policy is still meant for ``params``
            but was designed with ``model_params`` (e.g.
            ``KrangParams(body_mass=0.2 * 135.18)``: the mass modelled at 20 % of the truth).
            ``None``: the model is ``params``.
        max_current: the clip on the returned current, A (section 4.3); ``None``: unclipped.

    Attributes:
        K: the gain matrix, (1, 4) (python-control convention, ``u = -K s``).
        gains: the same gains as a vector, (4,).
        model: the parameters the gains were computed from.
    """

    def __init__(
        self,
        params: Optional[KrangParams] = None,
        Q: Optional[ArrayLike] = None,
        R: Optional[ArrayLike] = None,
        control_period: float = DEFAULT_CONTROL_PERIOD,
        discrete: bool = True,
        position_control: bool = True,
        model_params: Optional[KrangParams] = None,
        max_current: Optional[float] = DEFAULT_MAX_CURRENT,
    ):
        self.params = _params("params", params)
        self.model_params = _params("model_params", model_params)
        self.Q = _weights("Q", Q, 4)
        self.R = _weights("R", R, 1)
        # The task's own checks (and messages) for the two arguments the policy shares with it.
        task = TaskConfig(control_period=control_period, max_current=max_current)
        self.control_period = task.control_period
        self.discrete = flag("discrete", discrete)
        self.position_control = flag("position_control", position_control)
        self.max_current = task.max_current
        self._init_kwargs: dict[str, Any] = {
            "params": params,
            "Q": Q,
            "R": R,
            "control_period": control_period,
            "discrete": discrete,
            "position_control": position_control,
            "model_params": model_params,
            "max_current": max_current,
        }
        model = self.model
        A, B = linearize(model)
        if self.discrete:
            K = dlqr(*discretize(A, B, self.control_period), self.Q, self.R)[0]
        else:
            K = lqr(A, B, self.Q, self.R)[0]
        self.K = _frozen_gains(K, self.position_control)
        self.gains = self.K[0]

    @property
    def model(self) -> KrangParams:
        """The parameters the gains come from: ``model_params``, else ``params``, else the
        defaults."""
        return _design_model(self.params, self.model_params)

    def _describe(self) -> list[str]:
        parts = super()._describe()
        if not self.discrete:
            parts.append("discrete=False")
        else:
            parts.append(f"control_period={self.control_period:g}")
        if not self.position_control:
            parts.append("position_control=False")
        if self.model_params is not None:
            parts.append(f"model_params={self.model_params!r}")
        parts.append(f"max_current={self.max_current}")
        return parts


class GainPolicy(_LinearFeedback):
    """Fixed linear state feedback: ``u = -K obs`` with ``K`` as given, clipped to
    ``±max_current`` (for gains that are no LQR design, e.g. found by a direct search in
    :mod:`krang_env.control.tune`).

    Args:
        gains: ``K``, four finite numbers ``[k_phi, k_phidot, k_x, k_xdot]`` (A/rad, A s/rad,
            A/m, A s/m), ``u = -K s``.
        position_control: ``False`` zeroes the gain on ``x``, as :class:`LQRPolicy` does (the
            report's studies from section 4.2 on).
        max_current: the clip on the returned current, A; ``None``: unclipped.

    ``with_overrides`` takes these three arguments. It takes no ``model_params``: the gains do
    not come from a model, so there is no model to get wrong; a modelling-error scenario
    (``model_*``) raises TypeError, and the comparison runs its plant-side twin instead
    (:func:`krang_env.evaluation.scenarios.as_plant_error`), as it does for learned policies.

    Attributes:
        K: the gain matrix, (1, 4).
        gains: the same gains as a vector, (4,).
    """

    def __init__(
        self,
        gains: ArrayLike,
        position_control: bool = True,
        max_current: Optional[float] = DEFAULT_MAX_CURRENT,
    ):
        try:
            vector = np.asarray(gains, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(f"gains must be four numbers [k_phi, k_phidot, k_x, k_xdot], got {gains!r}") from None
        if vector.size != 4:
            raise ValueError(f"gains must hold four numbers [k_phi, k_phidot, k_x, k_xdot], got shape {vector.shape}")
        if not np.all(np.isfinite(vector)):
            raise ValueError(f"gains must be finite, got {vector.ravel().tolist()}")
        # The task's own check (and message) for the current limit.
        self.max_current = TaskConfig(max_current=max_current).max_current
        self.position_control = bool(position_control)
        self._init_kwargs = {
            "gains": vector.ravel().tolist(),
            "position_control": position_control,
            "max_current": max_current,
        }
        self.K = _frozen_gains(vector, self.position_control)
        self.gains = self.K[0]

    def _describe(self) -> list[str]:
        parts = super()._describe()
        if not self.position_control:
            parts.append("position_control=False")
        parts.append(f"max_current={self.max_current}")
        return parts


class LQGPolicy(LQRPolicy):
    """LQR on a Kalman estimate: ``u = -K [phi_hat, phidot_hat, x, xdot]`` (section 4.9.1).

    Takes the arguments of :class:`LQRPolicy` (the gains are the same) plus the filter's:

    Args:
        sample_time: the filter's ``T_s``, s; ``None``: ``control_period`` (it should be the
            env's control period: the filter takes one step per observation).
        process_noise: ``Q`` of the filter, (2, 2); ``None``: ``1e-3 I`` (eq. 28).
        measurement_noise: ``R`` of the filter, (2, 2); ``None``: ``I`` (eq. 28).

    ``phi`` and ``phidot`` are filtered by a :class:`KalmanObservationFilter` (one filter per
    env; ``x`` and ``xdot`` are used as measured), which is the policy's memory, kept inside it
    across ``predict`` calls (not in SB3's ``state``): each call is one control period, a
    filter restarts where ``episode_start`` is true (``None`` means "no new episode", except
    on the first call, when every filter starts), a call with another batch size starts every
    filter afresh, and :meth:`reset` forgets them all. A single observation (4,) uses a bank of
    one. Use one policy object per vector env.

    Attributes:
        estimates: the last filtered ``[phi_hat, phidot_hat]`` per env, (N, 2), or ``None``
            before the first call.
    """

    filters_observations = True

    def __init__(
        self,
        params: Optional[KrangParams] = None,
        Q: Optional[ArrayLike] = None,
        R: Optional[ArrayLike] = None,
        control_period: float = DEFAULT_CONTROL_PERIOD,
        discrete: bool = True,
        position_control: bool = True,
        model_params: Optional[KrangParams] = None,
        max_current: Optional[float] = DEFAULT_MAX_CURRENT,
        sample_time: Optional[float] = None,
        process_noise: Optional[ArrayLike] = None,
        measurement_noise: Optional[ArrayLike] = None,
    ):
        super().__init__(
            params=params,
            Q=Q,
            R=R,
            control_period=control_period,
            discrete=discrete,
            position_control=position_control,
            model_params=model_params,
            max_current=max_current,
        )
        self._init_kwargs.update(
            sample_time=sample_time, process_noise=process_noise, measurement_noise=measurement_noise
        )
        self.sample_time = self.control_period if sample_time is None else sample_time
        self.process_noise = None if process_noise is None else _weights("process_noise", process_noise, 2)
        self.measurement_noise = (
            None if measurement_noise is None else _weights("measurement_noise", measurement_noise, 2)
        )
        self._filter = KalmanObservationFilter(self.sample_time, self.process_noise, self.measurement_noise)

    @property
    def estimates(self) -> Optional[NDArray[np.float64]]:
        """The last filtered ``[phi_hat, phidot_hat]`` per env, (N, 2), or ``None`` before the
        first call."""
        return self._filter.estimates

    def reset(self) -> None:
        """Forget the filters: the next ``predict`` starts every filter from its measurement."""
        self._filter.reset()

    def predict(
        self,
        observation: ArrayLike,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """SB3's ``predict`` (see :meth:`LQRPolicy.predict`), filtering ``phi``/``phidot``
        first; see the class docstring for when filters restart.

        Raises:
            ValueError: ``observation`` of the wrong shape or not finite, or ``episode_start``
                of the wrong length.
        """
        obs, single = self._observations(observation)
        return self._currents(self._filter(obs, episode_start), single), state

    def _describe(self) -> list[str]:
        parts = super()._describe()
        if self.sample_time != self.control_period:
            parts.append(f"sample_time={self.sample_time:g}")
        if self.process_noise is not None:
            parts.append(f"process_noise={self.process_noise.tolist()}")
        if self.measurement_noise is not None:
            parts.append(f"measurement_noise={self.measurement_noise.tolist()}")
        return parts


class MPCPolicy(_LinearFeedback):
    """Constrained linear MPC on the measured state (:class:`krang_env._core.MPC`): the
    current limit is a hard constraint of the prediction, the discrete Riccati solution for
    ``(Q, R)`` its terminal cost. Wherever no constraint is active the action is exactly
    :class:`LQRPolicy`'s (``dlqr``'s ``u = -K obs``), found without a solve.

    Args:
        params: the plant the policy is meant for (``None``: the report's values); the
            predictions use it unless ``model_params`` is given.
        Q: state weight, (4, 4); default the identity (as :class:`LQRPolicy`).
        R: current weight, a number or (1, 1); default 1.
        control_period: the period of the zero-order-hold model, s; 2 ms by default.
        horizon: the prediction horizon, periods (1 to 2000); default 400 (0.8 s), which a
            kick near the physical limit needs (:func:`krang_env.kick_bound`).
        position_control: ``False`` hides ``x`` from the controller (it sees ``x = 0``): where
            unconstrained that is :class:`LQRPolicy`'s zeroed x gain exactly, and the robot
            balances and stops without returning to ``x = 0``.
        model_params: the (possibly wrong) model the predictions use, as for
            :class:`LQRPolicy`.
        max_current: the limit, A; ``None``: no limit, and the policy is then unclipped LQR
            (the MPC's optimum without constraints).
        num_threads: threads a batch of observations is solved on; results do not depend on it.

    Attributes:
        K: dlqr's gain, (1, 4), with the x gain zeroed without position control.
        gains: the same gains as a vector, (4,).
        mpc: the native controller, or ``None`` without a current limit.
    """

    def __init__(
        self,
        params: Optional[KrangParams] = None,
        Q: Optional[ArrayLike] = None,
        R: Optional[ArrayLike] = None,
        control_period: float = DEFAULT_CONTROL_PERIOD,
        horizon: int = 400,
        position_control: bool = True,
        model_params: Optional[KrangParams] = None,
        max_current: Optional[float] = DEFAULT_MAX_CURRENT,
        num_threads: int = 1,
    ):
        self.params = _params("params", params)
        self.model_params = _params("model_params", model_params)
        self.Q = _weights("Q", Q, 4)
        self.R = _weights("R", R, 1)
        task = TaskConfig(control_period=control_period, max_current=max_current)
        self.control_period = task.control_period
        self.position_control = flag("position_control", position_control)
        self.max_current = task.max_current
        self.horizon = horizon
        self._init_kwargs: dict[str, Any] = {
            "params": params,
            "Q": Q,
            "R": R,
            "control_period": control_period,
            "horizon": horizon,
            "position_control": position_control,
            "model_params": model_params,
            "max_current": max_current,
            "num_threads": num_threads,
        }
        # Without a limit there is nothing to constrain: dlqr's gains, as LQRPolicy computes them.
        self.mpc: Optional[MPC] = (
            None
            if self.max_current is None
            else MPC(
                self.model,
                Q=self.Q,
                R=self.R,
                horizon=horizon,
                control_period=self.control_period,
                max_current=self.max_current,
                num_threads=num_threads,
            )
        )
        A, B = linearize(self.model)
        K = dlqr(*discretize(A, B, self.control_period), self.Q, self.R)[0]
        self.K = _frozen_gains(K, self.position_control)
        self.gains = self.K[0]

    @property
    def model(self) -> KrangParams:
        """The parameters the predictions use: ``model_params``, else ``params``, else the
        defaults."""
        return _design_model(self.params, self.model_params)

    def _currents(self, states: NDArray[np.float64], single: bool) -> NDArray[np.float32]:
        if self.mpc is None:
            return super()._currents(states, single)
        seen = states if self.position_control else states * np.array([1.0, 1.0, 0.0, 1.0])
        u = self.mpc.control(np.ascontiguousarray(seen))
        actions = u.astype(np.float32).reshape(-1, 1)
        return actions[0] if single else actions

    def __getstate__(self) -> dict[str, Any]:
        # The native controller does not pickle; it is rebuilt from the arguments.
        return dict(self._init_kwargs)

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(**state)  # type: ignore[misc]

    def _describe(self) -> list[str]:
        parts = [f"horizon={self.horizon}", f"control_period={self.control_period:g}"]
        if not self.position_control:
            parts.append("position_control=False")
        if self.model_params is not None:
            parts.append(f"model_params={self.model_params!r}")
        parts.append(f"max_current={self.max_current}")
        return parts
