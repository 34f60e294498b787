"""What a controller survives: the largest kick, initial tilt and phi noise, by multisection
(:func:`krang_env.multisection.multisection`); and of a robot as built, the largest latency,
the lowest bus voltage, the coarsest encoder and the widest gear backlash.

Every controller runs through the same native vector env, one env per candidate, all
candidates of a round in one batch: a round tries ``points`` values of the quantity up to
and including the last bracket's top, for both signs, and keeps the interval between the
first value that failed and the one below it. Near its boundary, survival is not monotonic in
the kick (LQR survives some kicks a few hundred N above one it falls under: saturation and the
fall race), so the result is "the largest value that survived together with the grid below
it", good to a few hundred N; a controller that survives a larger kick after failing a smaller
one is credited with the smaller.

Conventions (as the report's sections 4.3 and 4.7): a kick is a force at the centre of mass
along the body's normal over the first ``kick_duration`` s, from rest, with the 50 A limit; a
tilt is an initial ``phi`` with zero rates and no kick; a noise level is the standard deviation
of Gaussian noise on the measured ``phi`` (the task's ``noise_std``), from rest with no kick,
and is survived when every one of a few seeded episodes is (the same seeds at every level, so
that the levels differ only in the noise's scale). A run survives when ``|phi|`` stays below
``phi_limit`` (0.5 rad) for ``duration`` s.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
from numpy.typing import NDArray

from krang_env._core import MAX_BACKLASH
from krang_env.envs.gymnasium_compat import AutoresetMode
from krang_env.envs.task import make_task_config
from krang_env.envs.vector import KrangBalanceVectorEnv
from krang_env.multisection import multisection
from krang_env.policy_loop import run_policy

__all__ = [
    "REALISM_SEARCHES",
    "Trajectory",
    "coarsest_encoder",
    "largest_kick",
    "largest_latency",
    "largest_noise",
    "largest_tilt",
    "lowest_supply_voltage",
    "survives",
    "trajectory",
    "widest_backlash",
]

#: Simulated time after the kick or from the tilted start, s: a fall comes within ~2 s.
DURATION = 5.0

#: Candidates per sign and round.
POINTS = 24

#: Episode length of the noise search, s: noise can topple a controller late, not only
#: within the ~2 s a kick takes.
NOISE_DURATION = 10.0

#: Seeded episodes per noise level.
NOISE_EPISODES = 4


class _Stacked:
    """Several vector envs stepped as one batch, so that one ``predict`` call per period
    serves them all (the envs differ in their task, e.g. the noise level)."""

    def __init__(self, envs: Sequence[KrangBalanceVectorEnv]):
        self.envs = list(envs)
        self.num_envs = sum(e.num_envs for e in self.envs)
        self._cuts = np.cumsum([e.num_envs for e in self.envs])[:-1]

    def step(self, actions: NDArray[np.float64]):
        parts = [e.step(a) for e, a in zip(self.envs, np.split(actions, self._cuts))]
        info = {key: np.concatenate([p[4][key] for p in parts]) for key in ("state", "current")}
        return tuple(np.concatenate([p[i] for p in parts]) for i in range(4)) + (info,)

    def close(self) -> None:
        for e in self.envs:
            e.close()


def _env(n: int, duration: float, env_kwargs: Optional[Mapping[str, Any]]) -> KrangBalanceVectorEnv:
    kwargs = {"kick_probability": 0.0, **dict(env_kwargs or {})}
    steps = int(round(duration / make_task_config(**kwargs).control_period))
    return KrangBalanceVectorEnv(n, max_episode_steps=steps, autoreset_mode=AutoresetMode.DISABLED, **kwargs)


def survives(
    policy: Any,
    *,
    initial_states: Optional[Sequence[Sequence[float]]] = None,
    impulses: Optional[Sequence[Optional[tuple[float, float, float]]]] = None,
    duration: float = DURATION,
    env_kwargs: Optional[Mapping[str, Any]] = None,
    seed: int = 0,
) -> NDArray[np.bool_]:
    """Whether ``policy`` keeps each of a batch of runs up for ``duration`` s.

    Args:
        policy: anything with SB3's batched ``predict``.
        initial_states: ``(M, 4)`` starts; default rest.
        impulses: one kick ``(force_N, start_s, duration_s)`` (or ``None``) per run; default none.
        duration: s.
        env_kwargs: task keywords (kicks are off unless given here or in ``impulses``).
        seed: the runs' seed (matters only for noise or randomisation in ``env_kwargs``).
    """
    if initial_states is None and impulses is None:
        raise ValueError("survives needs initial_states or impulses")
    n = len(initial_states) if initial_states is not None else len(impulses)  # type: ignore[arg-type]
    if impulses is not None and len(impulses) != n:
        raise ValueError(f"impulses must hold one entry per run ({n}), got {len(impulses)}")
    env = _env(n, duration, env_kwargs)
    starts = np.zeros((n, 4)) if initial_states is None else np.asarray(initial_states, dtype=np.float64).reshape(n, 4)
    obs, _ = env.reset(seed=seed, options={"initial_state": starts})
    if impulses is not None:
        obs = _kick_each(env, obs, starts, impulses)
    return ~_run(policy, [env], obs)


def _kick_each(
    env: KrangBalanceVectorEnv,
    obs: NDArray[np.float32],
    starts: NDArray[np.float64],
    impulses: Sequence[Optional[tuple[float, float, float]]],
) -> NDArray[np.float32]:
    """Restarts env ``i`` of a freshly reset ``env`` from ``starts[i]`` with the kick
    ``impulses[i]`` (one masked reset each, so that the others keep their draws), and returns
    the batch's observations."""
    obs = np.array(obs)
    for i, impulse in enumerate(impulses):
        mask = np.arange(env.num_envs) == i
        obs[i] = env.reset(options={"reset_mask": mask, "impulse": impulse, "initial_state": starts})[0][i]
    return obs


def _run(policy: Any, envs: Sequence[KrangBalanceVectorEnv], obs: NDArray[np.float32]) -> NDArray[np.bool_]:
    """Whether each run of ``envs`` (stepped as one batch from ``obs``, their observations
    concatenated) falls within the envs' episode length; closes the envs."""
    stacked = envs[0] if len(envs) == 1 else _Stacked(envs)
    fell = run_policy(policy, stacked, obs, _steps(envs[0]))
    stacked.close()
    return np.asarray(fell)


def _steps(env: KrangBalanceVectorEnv) -> int:
    steps = env.task_config.max_episode_steps
    assert steps is not None
    return int(steps)


def largest_kick(
    policy: Any,
    *,
    high: float = 30_000.0,
    resolution: float = 25.0,
    kick_duration: float = 0.1,
    duration: float = DURATION,
    env_kwargs: Optional[Mapping[str, Any]] = None,
    points: int = POINTS,
) -> float:
    """The largest kick magnitude, N, that ``policy`` survives from rest with either sign
    (within ``resolution``; ``high`` if it survives every candidate)."""

    def both_signs(forces: NDArray[np.float64]) -> NDArray[np.bool_]:
        impulses = [(s * f, 0.0, kick_duration) for s in (1.0, -1.0) for f in forces]
        ok = survives(policy, impulses=impulses, duration=duration, env_kwargs=env_kwargs)
        return ok[: len(forces)] & ok[len(forces) :]

    return multisection(both_signs, 0.0, high, points, None, resolution=resolution, include_hi=True)[0]


def largest_tilt(
    policy: Any,
    *,
    high: Optional[float] = None,
    resolution: float = 1e-3,
    duration: float = DURATION,
    env_kwargs: Optional[Mapping[str, Any]] = None,
    points: int = POINTS,
) -> float:
    """The largest initial tilt, rad, that ``policy`` recovers from with either sign, zero
    rates and no kick (the region of attraction along phi, section 4.7), within
    ``resolution``; at most the env's ``phi_limit`` (the default ``high``)."""
    if high is None:
        high = float(make_task_config(**dict(env_kwargs or {})).phi_limit) * (1.0 - 1e-9)

    def both_signs(tilts: NDArray[np.float64]) -> NDArray[np.bool_]:
        starts = [(s * t, 0.0, 0.0, 0.0) for s in (1.0, -1.0) for t in tilts]
        ok = survives(policy, initial_states=starts, duration=duration, env_kwargs=env_kwargs)
        return ok[: len(tilts)] & ok[len(tilts) :]

    return multisection(both_signs, 0.0, high, points, None, resolution=resolution, include_hi=True)[0]


def largest_noise(
    policy: Any,
    *,
    high: float = 1.0,
    resolution: float = 2e-3,
    episodes: int = NOISE_EPISODES,
    duration: float = NOISE_DURATION,
    env_kwargs: Optional[Mapping[str, Any]] = None,
    points: int = POINTS,
    seed: int = 0,
) -> float:
    """The largest std, rad, of Gaussian noise on the measured phi under which ``policy``
    keeps every one of ``episodes`` seeded runs from rest (no kick) up for ``duration`` s,
    within ``resolution``; ``high`` if it survives every candidate. The runs at every level
    reset with ``seed`` (env ``i`` of a level seeded ``seed + i``), so they meet the same
    draws, scaled.

    Raises:
        ValueError: ``high``, ``resolution``, ``episodes`` or ``points`` out of range.
    """
    if not (math.isfinite(high) and high > 0):
        raise ValueError(f"high must be a finite std > 0 rad, got {high!r}")
    if not (math.isfinite(resolution) and 0 < resolution < high):
        raise ValueError(f"resolution must be in (0, high = {high}) rad, got {resolution!r}")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    if isinstance(points, bool) or not isinstance(points, int) or points < 2:
        raise ValueError(f"points must be an integer >= 2, got {points!r}")
    base = dict(env_kwargs or {})
    other = tuple(base.pop("noise_std", (0.0, 0.0, 0.0, 0.0)))[1:]

    def every_seed(stds: NDArray[np.float64]) -> NDArray[np.bool_]:
        envs = [_env(episodes, duration, {**base, "noise_std": (float(std), *other)}) for std in stds]
        obs = np.concatenate(
            [e.reset(seed=seed, options={"initial_state": np.zeros((episodes, 4)), "impulse": None})[0] for e in envs]
        )
        return ~np.asarray(_run(policy, envs, obs).reshape(len(stds), episodes).any(axis=1))

    return multisection(every_seed, 0.0, high, points, None, resolution=resolution, include_hi=True)[0]


# -- A robot as built ---------------------------------------------------------------------------

#: The searches of a robot's gaps to the report's model (``krang-env compare --suite realism``).
REALISM_SEARCHES = ("latency", "voltage", "encoder", "backlash")

#: The kick of those searches, ``(force N, start s, duration s)``: the realism sweeps' 2000 N
#: over 0.1 s, here from rest at t = 0 with both signs.
REALISM_KICK = (2000.0, 0.0, 0.1)

#: Episode length of those searches, s: a latency topples a loop by a growing oscillation,
#: which takes longer than a kick's fall.
REALISM_DURATION = 10.0

#: The bus the voltage search starts from, V (the assumed 24 V of docs/actuation.md).
NOMINAL_SUPPLY_VOLTAGE = 24.0

#: The current loop of the voltage search, s (the assumed 0.3 ms; the motor sweep's).
SEARCH_CURRENT_TIME_CONSTANT = 3e-4

#: The encoders the encoder search tries, counts per wheel revolution: 2^20 down to 1.
ENCODER_LADDER = tuple(2**k for k in range(20, -1, -1))


def _survives_tasks(policy: Any, tasks: Sequence[Mapping[str, Any]], duration: float) -> NDArray[np.bool_]:
    """Whether ``policy`` keeps :data:`REALISM_KICK` of both signs up from rest under each of
    ``tasks`` (task keywords), all of them stepped as one batch."""
    force, start, length = REALISM_KICK
    kicks = [(sign * force, start, length) for sign in (1.0, -1.0)]
    rest = np.zeros((2, 4))
    envs = [_env(2, duration, task) for task in tasks]
    obs = [
        _kick_each(env, env.reset(seed=0, options={"initial_state": rest, "impulse": None})[0], rest, kicks)
        for env in envs
    ]
    return ~np.asarray(_run(policy, envs, np.concatenate(obs)).reshape(len(tasks), 2).any(axis=1))


def largest_latency(
    policy: Any,
    *,
    high: float = 250.0,
    resolution: float = 0.5,
    duration: float = REALISM_DURATION,
    points: int = POINTS,
) -> float:
    """The largest latency of the command, control periods (``action_delay``, 2 ms each),
    under which ``policy`` keeps :data:`REALISM_KICK` of both signs up from rest, within
    ``resolution``; ``high`` if it survives every candidate."""

    def each(delays: NDArray[np.float64]) -> NDArray[np.bool_]:
        return _survives_tasks(policy, [{"action_delay": float(d)} for d in delays], duration)

    return multisection(each, 0.0, high, points, None, resolution=resolution, include_hi=True)[0]


def lowest_supply_voltage(
    policy: Any,
    *,
    nominal: float = NOMINAL_SUPPLY_VOLTAGE,
    resolution: float = 0.05,
    duration: float = REALISM_DURATION,
    points: int = POINTS,
) -> float:
    """The lowest bus voltage, V (``supply_voltage``, the 0.3 ms current loop, 0.3 Ω windings),
    on which ``policy`` keeps :data:`REALISM_KICK` of both signs up from rest, searched
    downwards from ``nominal`` within ``resolution``; ``nominal`` if it falls at every
    candidate below it."""

    def each(drops: NDArray[np.float64]) -> NDArray[np.bool_]:
        tasks = [
            {"supply_voltage": nominal - float(d), "current_time_constant": SEARCH_CURRENT_TIME_CONSTANT} for d in drops
        ]
        return _survives_tasks(policy, tasks, duration)

    return (
        nominal - multisection(each, 0.0, nominal - resolution, points, None, resolution=resolution, include_hi=True)[0]
    )


def coarsest_encoder(
    policy: Any, *, ladder: Sequence[int] = ENCODER_LADDER, duration: float = REALISM_DURATION
) -> float:
    """The fewest counts per wheel revolution (``sensor_encoder_cpr``) of the ``ladder``, from
    the finest down, at which ``policy`` keeps :data:`REALISM_KICK` of both signs up from rest
    with every finer encoder of the ladder too; NaN if it falls with the finest."""
    ladder = sorted(ladder, reverse=True)
    ok = _survives_tasks(policy, [{"sensor_encoder_cpr": int(c)} for c in ladder], duration)
    kept = int(np.argmin(ok)) if not ok.all() else len(ladder)
    return float(ladder[kept - 1]) if kept else math.nan


def widest_backlash(
    policy: Any,
    *,
    high: float = MAX_BACKLASH,
    resolution: float = 1e-3,
    duration: float = REALISM_DURATION,
    points: int = POINTS,
) -> float:
    """The widest gear dead band, rad at the wheel (``backlash``), with which ``policy`` keeps
    :data:`REALISM_KICK` of both signs up from rest, within ``resolution``; ``high`` (at most
    the largest accepted, :data:`~krang_env._core.MAX_BACKLASH`) if it survives every
    candidate."""

    def each(widths: NDArray[np.float64]) -> NDArray[np.bool_]:
        return _survives_tasks(policy, [{"backlash": float(w)} for w in widths], duration)

    return multisection(each, 0.0, high, points, None, resolution=resolution, include_hi=True)[0]


@dataclass(frozen=True)
class Trajectory:
    """One run's true state and applied current at the control instants."""

    time: NDArray[np.float64]
    state: NDArray[np.float64]
    current: NDArray[np.float64]
    fell: bool


def trajectory(
    policy: Any,
    impulse: Optional[tuple[float, float, float]],
    *,
    duration: float = 10.0,
    env_kwargs: Optional[Mapping[str, Any]] = None,
) -> Trajectory:
    """The run of ``policy`` from rest under ``impulse`` for ``duration`` s (kicks otherwise
    off): true states ``(T, 4)`` and applied currents ``(T,)`` after each period."""
    env = _env(1, duration, env_kwargs)
    obs, info = env.reset(seed=0, options={"impulse": impulse, "initial_state": np.zeros(4)})
    states, currents = [], []

    def record(alive: NDArray[np.bool_], info: dict[str, Any]) -> None:
        states.append(np.array(info["state"], dtype=np.float64))
        currents.append(np.array(info["current"], dtype=np.float64))

    fell = run_policy(policy, env, obs, _steps(env), on_step=record)
    period = env.task_config.control_period
    env.close()
    state = np.vstack([np.asarray(info["state"], dtype=np.float64)[:1], *[s[:1] for s in states]])
    current = np.concatenate([[0.0], [c[0] for c in currents]])
    return Trajectory(time=np.arange(len(state)) * period, state=state, current=current, fell=bool(fell[0]))
