"""Closed-loop rollouts of linear state feedback, N envs × T steps in one Rust call.

The engine of the report's sweeps (gains, control periods, region of attraction, modelling
errors, noise): every env is stepped by the same Rust code as the Gymnasium environments.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Optional, Union

from numpy.typing import ArrayLike

from krang_env._core import KrangParams, RolloutResult
from krang_env._core import rollout as _native_rollout
from krang_env.envs.task import make_task_config

Impulse = tuple[float, float, float]


def rollout(
    gains: ArrayLike,
    initial_states: ArrayLike,
    steps: int,
    *,
    params: Union[KrangParams, Sequence[KrangParams], None] = None,
    impulse: Union[Impulse, Sequence[Optional[Impulse]], None] = None,
    kalman: bool = False,
    seed: int = 0,
    record_every: int = 1,
    num_threads: int = 1,
    **scenario: Any,
) -> RolloutResult:
    """Roll out ``u = −K ŝ`` for N envs over ``steps`` control periods.

    Args:
        gains: ``K``, shape (4,) for all envs or (N, 4), with u = −K ŝ in A.
        initial_states: ``[phi, phidot, x, xdot]`` per env, shape (4,) or (N, 4) (rad, rad/s,
            m, m/s); N is its number of rows.
        steps: number of control periods T.
        params: the true plant, one KrangParams for all envs or one per env (default: the
            scenario's ``params``). Gains computed from other parameters model the modelling
            errors of section 4.8.
        impulse: ``(force_N, start_s, duration_s)`` for all envs, or one (or None) per env.
            Without it no kick happens unless the scenario sets ``kick_probability``.
        kalman: estimate phi and phidot with the Kalman filter of section 4.9.1 (eq. 28).
        seed: env i's noise generator is seeded with ``seed + i``.
        record_every: keep every k-th step (must divide ``steps``), to bound memory.
        num_threads: threads; the results do not depend on it.
        **scenario: task arguments of :class:`krang_env.KrangBalanceEnv` — ``control_period``,
            ``max_current``, ``noise_std``, ``phi_bias``, ``phi_limit`` (a body past it counts
            as fallen and is held there), ... Kicks are off unless ``kick_probability`` is set.

    Returns:
        A :class:`krang_env._core.RolloutResult`: ``states`` (N, T/k + 1, 4), ``measured`` and
        ``estimated`` (N, T/k, 4), ``currents`` (N, T/k), ``fell``, ``fall_step``, ``cost``
        (∫ sᵀs + u² dt) per env, and ``t``.
    """
    scenario.setdefault("kick_probability", 0.0)
    config = make_task_config(**scenario)
    return _native_rollout(
        gains,
        initial_states,
        steps,
        config,
        params=params,
        impulse=impulse,
        kalman=kalman,
        seed=seed,
        record_every=record_every,
        num_threads=num_threads,
    )
