"""The tuning set of the linear reference and the objective a gain is judged by: the four
groups of drawn episodes, their seeds (disjoint from the held-out ones), the search spaces
and :class:`Objective`. :mod:`krang_env.control.tune` describes them and runs the search.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Callable, Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray

from krang_env._core import DEFAULT_CONTROL_PERIOD, MAX_NUM_THREADS, KrangParams
from krang_env.checks import check_count
from krang_env.control.policies import LQRPolicy
from krang_env.control.rollouts import rollout

#: First episode seed of the tuning set.
TUNING_SEED = 10_000


#: First episode seed of the held-out report (the comparison's seeds start at 0 too).
HELD_OUT_SEED = 0


#: Seed offset between groups, and so the most episodes a group may have.
MAX_EPISODES = 1000


#: The search spaces of :func:`tune`.
SPACES = ("lqr", "gains")


#: ``"lqr"``: bounds of ``log10`` of each diagonal entry of Q (R = 1).
LQR_BOUNDS: tuple[tuple[float, float], ...] = ((-3.0, 5.0),) * 4


#: ``"gains"``: bounds of ``[k_phi, k_phidot, k_x, k_xdot]`` (A/rad, A s/rad, A/m, A s/m).
#: Q = I is ``[-225, -70, -1, -7.8]``; the bounds leave room on both sides of it and of the
#: stiffer gains that survive larger kicks.
GAIN_BOUNDS: tuple[tuple[float, float], ...] = ((-2000.0, 0.0), (-300.0, 0.0), (-20.0, 5.0), (-80.0, 5.0))


Draw = tuple[NDArray[np.float64], Optional[tuple[float, float, float]], Optional[KrangParams]]


def _sign(rng: np.random.Generator) -> float:
    return 1.0 if rng.random() < 0.5 else -1.0


def _draw_nominal(rng: np.random.Generator) -> Draw:
    # KrangBalance-v0's own distribution: tilt uniform in ±0.05 rad, one kick of 0-2000 N
    # (either sign) starting at 1-8 s, 0.1 s long.
    start = np.array([rng.uniform(-0.05, 0.05), 0.0, 0.0, 0.0])
    return start, (_sign(rng) * rng.uniform(0.0, 2000.0), rng.uniform(1.0, 8.0), 0.1), None


def _draw_hard_kick(rng: np.random.Generator) -> Draw:
    return np.zeros(4), (_sign(rng) * rng.uniform(10_000.0, 30_000.0), 0.0, 0.1), None


def _draw_noise(rng: np.random.Generator) -> Draw:
    return np.zeros(4), (_sign(rng) * rng.uniform(0.0, 2000.0), 0.0, 0.1), None


def _draw_plant(rng: np.random.Generator) -> Draw:
    nominal = KrangParams()
    scale = lambda: float(np.exp(rng.uniform(math.log(0.5), math.log(2.0))))  # noqa: E731
    plant = nominal.replace(
        body_mass=nominal.body_mass * scale(),
        body_inertia=nominal.body_inertia * scale(),
        com_height=nominal.com_height * scale(),
    )
    return np.zeros(4), (_sign(rng) * rng.uniform(0.0, 8000.0), 0.0, 0.1), plant


@dataclass(frozen=True)
class TuningGroup:
    """Episodes drawn the same way, run under one task config (one rollout call).

    Attributes:
        name: the group's name in reports.
        description: how its episodes are drawn.
        duration: episode length, s.
        position_control: ``False`` zeroes the gain on ``x`` in this group.
        task: task arguments of the rollout (e.g. ``noise_std``); the 50 A limit is the default.
        draw: episode seed's generator -> (initial state, kick, true plant or ``None``).
    """

    name: str
    description: str
    duration: float
    position_control: bool
    task: Mapping[str, Any]
    draw: Callable[[np.random.Generator], Draw] = field(repr=False)

    @property
    def steps(self) -> int:
        """Control periods per episode."""
        period = float(self.task.get("control_period", DEFAULT_CONTROL_PERIOD))
        return int(round(self.duration / period))

    @property
    def noisy(self) -> bool:
        """Whether the episodes' measurements are noisy (then the noise seed matters)."""
        return any(v != 0.0 for v in self.task.get("noise_std", (0.0,) * 4))


#: The tuning set (see the module docstring).
TUNING_GROUPS: tuple[TuningGroup, ...] = (
    TuningGroup(
        "registered task",
        "KrangBalance-v0's draws: tilt U(±0.05 rad), one kick U(0, 2000) N either sign at U(1, 8) s for 0.1 s; "
        "full gains, 10 s",
        10.0,
        True,
        {},
        _draw_nominal,
    ),
    TuningGroup(
        "hard kicks",
        "from rest, a kick U(10, 30) kN either sign over the first 0.1 s; x gain zeroed, 5 s",
        5.0,
        False,
        {},
        _draw_hard_kick,
    ),
    TuningGroup(
        "phi noise",
        "Gaussian noise of 0.05 rad std on the measured phi, from rest, a kick U(0, 2000) N either sign over the "
        "first 0.1 s; x gain zeroed, 10 s",
        10.0,
        False,
        {"noise_std": (0.05, 0.0, 0.0, 0.0)},
        _draw_noise,
    ),
    TuningGroup(
        "wrong plant",
        "true body mass, inertia and COM height each 0.5-2 x nominal (log-uniform), from rest, a kick "
        "U(0, 8000) N either sign over the first 0.1 s; x gain zeroed, 5 s",
        5.0,
        False,
        {},
        _draw_plant,
    ),
)


def episode_seeds(seed: int, episodes: int, groups: Sequence[TuningGroup] = TUNING_GROUPS) -> list[list[int]]:
    """The episode seeds per group: ``seed + MAX_EPISODES * g + i``."""
    check_count("seed", seed, 0)
    check_count("episodes", episodes, 1, MAX_EPISODES)
    return [[seed + MAX_EPISODES * g + i for i in range(episodes)] for g in range(len(groups))]


def check_disjoint(tuning_seed: int, held_out_seed: int, episodes: int, groups: int = len(TUNING_GROUPS)) -> None:
    """Raises ValueError unless the tuning and held-out episode seeds are disjoint."""
    span = MAX_EPISODES * groups
    if abs(tuning_seed - held_out_seed) < span:
        raise ValueError(
            f"tuning_seed ({tuning_seed}) and held_out_seed ({held_out_seed}) must be at least {span} apart "
            f"({groups} groups x {MAX_EPISODES} seeds), so that the tuning and held-out episodes are disjoint"
        )
    check_count("episodes", episodes, 1, MAX_EPISODES)


@dataclass(frozen=True)
class _Episodes:
    """One group's drawn episodes."""

    group: TuningGroup
    seeds: list[int]
    starts: NDArray[np.float64]
    impulses: list[Optional[tuple[float, float, float]]]
    params: Optional[list[KrangParams]]


def _draw(group: TuningGroup, seeds: list[int]) -> _Episodes:
    draws = [group.draw(np.random.default_rng(s)) for s in seeds]
    params = [d[2] for d in draws]
    return _Episodes(
        group,
        seeds,
        np.array([d[0] for d in draws], dtype=np.float64),
        [d[1] for d in draws],
        None if all(p is None for p in params) else [p or KrangParams() for p in params],
    )


@dataclass(frozen=True)
class Evaluation:
    """Candidates over the episodes of every group: ``fell`` and ``cost`` are (P, G, E)."""

    groups: tuple[str, ...]
    fell: NDArray[np.bool_]
    cost: NDArray[np.float64]

    @property
    def success(self) -> NDArray[np.float64]:
        """Success rate over every episode, (P,)."""
        return 1.0 - self.fell.reshape(len(self.fell), -1).mean(axis=1)

    def group_costs(self) -> NDArray[np.float64]:
        """Mean cost over the episodes that stayed up, per candidate and group, (P, G); NaN
        where none did."""
        up = ~self.fell
        total = np.where(up, self.cost, 0.0).sum(axis=2)
        count = up.sum(axis=2)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(count > 0, total / np.maximum(count, 1), np.nan)


@dataclass
class Objective:
    """The objective of the module docstring on one seed set, for whole populations.

    Args:
        seed: first episode seed (:data:`TUNING_SEED` for tuning, :data:`HELD_OUT_SEED` for
            the held-out report).
        episodes: episodes per group, 1 to :data:`MAX_EPISODES`.
        groups: the tuning set.
        num_threads: rollout threads (results do not depend on it).
    """

    seed: int
    episodes: int
    groups: Sequence[TuningGroup] = TUNING_GROUPS
    num_threads: int = field(default_factory=lambda: min(os.cpu_count() or 1, MAX_NUM_THREADS))

    def __post_init__(self) -> None:
        self.seeds = episode_seeds(self.seed, self.episodes, self.groups)
        self._episodes = [_draw(g, s) for g, s in zip(self.groups, self.seeds)]
        # The cost scale of every group: Q = I's mean cost on the same episodes.
        reference = self.evaluate(LQRPolicy().gains[None, :])
        self.reference_costs = reference.group_costs()[0]
        self.evaluations = 0

    def evaluate(self, gains: ArrayLike) -> Evaluation:
        """Runs every candidate ``gains`` (P, 4) over every episode; non-finite gains count as
        fallen."""
        K = np.atleast_2d(np.asarray(gains, dtype=np.float64))
        if K.ndim != 2 or K.shape[1] != 4:
            raise ValueError(f"gains must have shape (P, 4), got {np.shape(gains)}")
        P, E, G = len(K), self.episodes, len(self.groups)
        fell = np.ones((P, G, E), dtype=bool)
        cost = np.full((P, G, E), np.inf)
        ok = np.all(np.isfinite(K), axis=1)
        for g, eps in enumerate(self._episodes):
            group_gains = K[ok].copy()
            if not eps.group.position_control:
                group_gains[:, 2] = 0.0
            if not len(group_gains):
                continue
            f, c = self._run(eps, group_gains)
            fell[ok, g], cost[ok, g] = f, c
        return Evaluation(tuple(g.name for g in self.groups), fell, cost)

    def _run(self, eps: _Episodes, gains: NDArray[np.float64]) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
        P, E, steps = len(gains), len(eps.seeds), eps.group.steps
        # Env i's noise is seeded seed + i: one call per candidate starting at the first
        # episode seed gives episode i its own seed's noise, the same for every candidate.
        calls = [slice(p, p + 1) for p in range(P)] if eps.group.noisy else [slice(0, P)]
        fell = np.empty((P, E), dtype=bool)
        cost = np.empty((P, E))
        for rows in calls:
            n = rows.stop - rows.start
            result = rollout(
                np.repeat(gains[rows], E, axis=0),
                np.tile(eps.starts, (n, 1)),
                steps,
                params=None if eps.params is None else eps.params * n,
                impulse=eps.impulses * n,
                seed=eps.seeds[0],
                record_every=steps,
                num_threads=self.num_threads,
                **eps.group.task,
            )
            fell[rows] = np.asarray(result.fell).reshape(n, E)
            cost[rows] = np.asarray(result.cost).reshape(n, E)
        return fell, cost

    def loss(self, evaluation: Evaluation) -> NDArray[np.float64]:
        """The objective of each candidate, (P,): (falls + r / (1 + r)) / episodes."""
        falls = evaluation.fell.reshape(len(evaluation.fell), -1).sum(axis=1)
        ratio = self.cost_ratio(evaluation)
        term = 1.0 - 1.0 / (1.0 + ratio)  # r / (1 + r), and 1 for r = inf
        return (falls + term) / evaluation.fell[0].size

    def cost_ratio(self, evaluation: Evaluation) -> NDArray[np.float64]:
        """``r`` of each candidate, (P,): the mean over groups of its mean cost over the
        episodes kept up divided by Q = I's. A group where either kept none up is left out;
        with none left, ``r`` is inf."""
        ratios = evaluation.group_costs() / self.reference_costs
        kept = np.isfinite(ratios)
        count = kept.sum(axis=1)
        total = np.where(kept, ratios, 0.0).sum(axis=1)
        return np.where(count > 0, total / np.maximum(count, 1), np.inf)

    def __call__(self, gains: ArrayLike) -> NDArray[np.float64]:
        """:meth:`loss` of :meth:`evaluate`, counting the candidates evaluated."""
        evaluation = self.evaluate(gains)
        self.evaluations += len(evaluation.fell)
        return self.loss(evaluation)

    def report(self, gains: ArrayLike) -> dict[str, Any]:
        """Objective, success rate, cost ratio and per-group figures of one gain vector."""
        evaluation = self.evaluate(np.asarray(gains, dtype=np.float64)[None, :])
        costs = evaluation.group_costs()[0]
        return {
            "objective": float(self.loss(evaluation)[0]),
            "success_rate": float(evaluation.success[0]),
            "cost_ratio_to_q_identity": float(self.cost_ratio(evaluation)[0]),
            "groups": {
                name: {
                    "success_rate": float(1.0 - evaluation.fell[0, g].mean()),
                    "mean_cost": None if math.isnan(costs[g]) else float(costs[g]),
                }
                for g, name in enumerate(evaluation.groups)
            },
        }


def gains_of(space: str, x: ArrayLike) -> NDArray[np.float64]:
    """The gains (P, 4) of search points ``x`` (P, 4) of ``space``: ``"gains"`` as they are,
    ``"lqr"`` the discrete LQR gains of ``Q = diag(10**x)``, ``R = 1`` (NaN where the design
    fails)."""
    points = np.atleast_2d(np.asarray(x, dtype=np.float64))
    if space == "gains":
        return points.copy()
    if space != "lqr":
        raise ValueError(f"space must be one of {SPACES}, got {space!r}")
    out = np.full((len(points), 4), np.nan)
    for i, logq in enumerate(points):
        try:
            out[i] = LQRPolicy(Q=np.diag(10.0**logq)).gains
        except (ValueError, RuntimeError):
            pass  # an unsolvable Riccati equation: the candidate counts as fallen
    return out
