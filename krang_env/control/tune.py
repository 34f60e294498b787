"""A tuned linear reference: the gains ``u = -K s`` (50 A limit) that do best on a tuning set.

The report's LQR (``Q = I``, ``R = 1``) is a weak reference against kicks under the 50 A limit;
a learned policy that beats it has beaten one linear design, not linear feedback. This module
searches for the linear feedback that does best on a stated objective, so that the comparison
(:func:`krang_env.studies.comparison.reference_controllers`, "LQR (tuned)") has a stronger reference::

    from krang_env.control.tune import tuned_policy

    policy = tuned_policy()          # the shipped result (tuned_gains.json), an LQR-type policy

**The tuning set** (:data:`TUNING_GROUPS`): four groups of randomly drawn episodes, chosen so
that every episode can tell two gains apart (the report's initial-tilt study cannot: Q = I
recovers from 0.47 of the 0.5 rad limit already): the registered task (start tilt and a kick
of up to 2000 N at 1-8 s, full gains), hard kicks from rest (10-30 kN for 0.1 s; Q = I falls
above about 12.6 kN), phi measurement noise of 0.05 rad std with a kick of up to 2000 N (Q = I
and stiffer gains stay up; it prices the noise a gain lets through into the cost), and a wrong
plant (body mass, inertia and COM height each 0.5-2 times nominal, log-uniform) with a kick of
up to 8000 N. As in the report's studies, the gain on ``x`` is zeroed in every group
but the registered task. Each episode's start, kick and plant are drawn from its own seed; the
noise of episode ``i`` is seeded with the same seed, so every candidate meets the same episodes.

**Seeds**: the tuning draws episode seeds from :data:`TUNING_SEED` (10 000) up; the held-out
report uses seeds from :data:`HELD_OUT_SEED` (0, where the comparison's seeds start). Episode
``i`` of group ``g`` has seed ``seed + 1000 g + i``, so with at most :data:`MAX_EPISODES`
episodes per group the two sets are disjoint (:func:`check_disjoint` enforces it).

**The objective** (:class:`Objective`, lower is better): the number of episodes that fell, plus
a cost term in [0, 1): ``r / (1 + r)`` where ``r`` is the mean over groups of the mean cost of
the episodes that stayed up (``∫ sᵀs + u² dt``, the task's weights), each divided by the same
figure for Q = I on the same seeds; the sum is divided by the number of episodes. So one more
episode kept up always beats any cost, and between gains that keep up as many episodes the
cheaper one wins (``r = 1``: as costly as Q = I).

**The searches** (:func:`tune`): SciPy's ``differential_evolution`` over either

* ``"lqr"``: the LQR weights ``log10 diag(Q)`` in [-3, 5] each, ``R = 1`` (``K`` depends on
  ``Q / R`` only, so ``R`` is no fifth degree of freedom), the discrete design at 2 ms
  (:class:`krang_env.control.policies.LQRPolicy`); or
* ``"gains"``: ``K`` directly, in :data:`GAIN_BOUNDS`.

Q = I is put into the first population, and selection is greedy, so the result is never worse
than Q = I on the tuning set. A generation evaluates the whole population in one
:func:`krang_env.rollout` call per group (the noise group: one call per candidate, so that the
noise draws are the same for every candidate). It stops after ``maxiter`` generations or when
the population's objective values have converged (SciPy's ``tol``: their standard deviation
below ``tol`` times their mean's magnitude); the budget is at most
``(maxiter + 1) * popsize * 4`` candidates, each over ``4 * episodes`` episodes.

``krang-env tune`` runs both searches, reports Q = I and both results on the tuning and the
held-out seeds and writes the JSON that :func:`tuned_policy` loads. Needs SciPy
(``pip install "krang-env[plots]"``); tqdm for the progress bar, optional.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Callable, Optional, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from krang_env._core import DEFAULT_CONTROL_PERIOD, MAX_NUM_THREADS, KrangParams
from krang_env.arguments import ArgumentParser
from krang_env.checks import check_count
from krang_env.control.policies import GainPolicy, LQRPolicy
from krang_env.control.rollouts import rollout
from krang_env.outputs import atomic_file, check_file
from krang_env.seeds import TUNING, check_within

__all__ = [
    "GAIN_BOUNDS",
    "HELD_OUT_SEED",
    "LQR_BOUNDS",
    "MAX_EPISODES",
    "SPACES",
    "TUNED_GAINS",
    "TUNING_GROUPS",
    "TUNING_SEED",
    "Evaluation",
    "Objective",
    "TuneResult",
    "TuningGroup",
    "check_disjoint",
    "episode_seeds",
    "gains_of",
    "load_tuned",
    "main",
    "tune",
    "tuned_policy",
]

#: First episode seed of the tuning set.
TUNING_SEED = 10_000

#: First episode seed of the held-out report (the comparison's seeds start at 0 too).
HELD_OUT_SEED = 0

#: Seed offset between groups, and so the most episodes a group may have.
MAX_EPISODES = 1000

#: The most generations a search may run: 160 times the default, far past convergence.
MAX_GENERATIONS = 10_000

#: The largest ``popsize`` (``popsize * 4`` candidates a generation): each candidate's episodes
#: are envs of one native rollout, and 4000 candidates of 64 episodes in 4 groups already make
#: a million envs.
MAX_POPSIZE = 1000

#: The search spaces of :func:`tune`.
SPACES = ("lqr", "gains")

#: ``"lqr"``: bounds of ``log10`` of each diagonal entry of Q (R = 1).
LQR_BOUNDS: tuple[tuple[float, float], ...] = ((-3.0, 5.0),) * 4

#: ``"gains"``: bounds of ``[k_phi, k_phidot, k_x, k_xdot]`` (A/rad, A s/rad, A/m, A s/m).
#: Q = I is ``[-225, -70, -1, -7.8]``; the bounds leave room on both sides of it and of the
#: stiffer gains that survive larger kicks.
GAIN_BOUNDS: tuple[tuple[float, float], ...] = ((-2000.0, 0.0), (-300.0, 0.0), (-20.0, 5.0), (-80.0, 5.0))

#: The shipped result of ``krang-env tune`` (see docs/tuning.md).
TUNED_GAINS = "tuned_gains.json"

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


@dataclass
class TuneResult:
    """The outcome of one search.

    Attributes:
        space: ``"lqr"`` or ``"gains"``.
        x: the best search point (``log10 diag(Q)`` or ``K``).
        gains: its ``K``, (4,).
        objective: its tuning objective.
        generations: generations run.
        evaluations: candidates evaluated.
        stopped: why it stopped (SciPy's message).
        wall_s: seconds.
        history: the best objective after each generation.
    """

    space: str
    x: NDArray[np.float64]
    gains: NDArray[np.float64]
    objective: float
    generations: int
    evaluations: int
    stopped: str
    wall_s: float
    history: list[float]

    @property
    def weights(self) -> Optional[dict[str, Any]]:
        """``{"Q_diag": [...], "R": 1.0}`` for an LQR result, else ``None``."""
        if self.space != "lqr":
            return None
        return {"Q_diag": (10.0 ** np.asarray(self.x)).tolist(), "R": 1.0}


def _start_point(space: str) -> NDArray[np.float64]:
    return np.zeros(4) if space == "lqr" else np.array(LQRPolicy().gains)


def tune(
    space: str = "lqr",
    *,
    objective: Optional[Objective] = None,
    episodes: int = 64,
    seed: int = TUNING_SEED,
    maxiter: int = 60,
    popsize: int = 10,
    tol: float = 0.01,
    optimizer_seed: int = 0,
    progress: bool = False,
) -> TuneResult:
    """Searches ``space`` for the gains that minimise the objective on the tuning seeds.

    Args:
        space: ``"lqr"`` (LQR weights) or ``"gains"`` (K directly).
        objective: the objective to use (built from ``episodes`` and ``seed`` when ``None``;
            pass one to share it between searches).
        episodes: episodes per group, 1 to :data:`MAX_EPISODES`.
        seed: first episode seed; must be at least :data:`MAX_EPISODES` x groups away from
            :data:`HELD_OUT_SEED` so that the held-out report is on other episodes.
        maxiter: the most generations, 1 to :data:`MAX_GENERATIONS`.
        popsize: candidates per generation are ``popsize * 4``; 2 to :data:`MAX_POPSIZE`.
        tol: SciPy's relative convergence tolerance, > 0.
        optimizer_seed: the optimiser's seed.
        progress: a tqdm bar per generation (silently none without tqdm).

    Raises:
        ValueError: an argument out of range (the message names it).
        ImportError: SciPy missing (with the install hint).
    """
    if space not in SPACES:
        raise ValueError(f"space must be one of {SPACES}, got {space!r}")
    check_count("maxiter", maxiter, 1, MAX_GENERATIONS)
    check_count("popsize", popsize, 2, MAX_POPSIZE)
    check_count("optimizer_seed", optimizer_seed, 0)
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
        raise ValueError(f"tol must be a finite number > 0, got {tol!r}")
    if objective is None:
        check_disjoint(seed, HELD_OUT_SEED, episodes)
        check_within(TUNING, seed, MAX_EPISODES * len(TUNING_GROUPS), "seed")
        objective = Objective(seed, episodes)
    else:
        check_disjoint(objective.seed, HELD_OUT_SEED, objective.episodes, len(objective.groups))
    try:
        from scipy.optimize import differential_evolution
    except ImportError as exc:
        from krang_env.extras import install_hint

        raise ImportError(install_hint(exc, "krang_env.control.tune") or str(exc)) from None

    bounds = LQR_BOUNDS if space == "lqr" else GAIN_BOUNDS
    history: list[float] = []
    bar = _bar(maxiter, space) if progress else None
    start = time.perf_counter()
    first = objective.evaluations

    def loss(x: NDArray[np.float64]) -> NDArray[np.float64]:
        # SciPy's vectorized form: x is (4, S), one column per candidate.
        return objective(gains_of(space, x.T))

    def generation(intermediate_result: Any) -> None:
        history.append(float(intermediate_result.fun))
        if bar is not None:
            bar.set_postfix(objective=f"{intermediate_result.fun:.4f}")
            bar.update(1)

    # scipy-stubs types neither the vectorized objective ((4, S) in, (S,) out) nor bounds as a
    # sequence of (min, max) pairs, both documented forms of differential_evolution.
    result = differential_evolution(
        loss,  # type: ignore[arg-type]
        bounds,  # type: ignore[arg-type]
        x0=_start_point(space),
        popsize=popsize,
        maxiter=maxiter,
        tol=tol,
        seed=optimizer_seed,
        init="sobol",
        polish=False,  # the objective is piecewise constant in the falls: no gradient to polish with
        updating="deferred",
        vectorized=True,
        callback=generation,
    )
    if bar is not None:
        bar.close()
    return TuneResult(
        space=space,
        x=np.asarray(result.x, dtype=np.float64),
        gains=gains_of(space, result.x)[0],
        objective=float(result.fun),
        generations=int(result.nit),
        evaluations=objective.evaluations - first,
        stopped=str(result.message),
        wall_s=time.perf_counter() - start,
        history=history,
    )


def _bar(total: int, space: str) -> Any:
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, desc=f"tune {space}", unit="gen", file=sys.stderr)


# -- the shipped result --------------------------------------------------------------------


def load_tuned(path: Union[str, os.PathLike, None] = None) -> dict[str, Any]:
    """The record written by ``krang-env tune`` (default: the shipped :data:`TUNED_GAINS`)."""
    if path is None:
        text = resources.files("krang_env.control").joinpath(TUNED_GAINS).read_text(encoding="utf-8")
    else:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    record = json.loads(text)
    if record.get("reference") not in record.get("designs", {}):
        raise ValueError(f"{path or TUNED_GAINS}: 'reference' must name one of its 'designs'")
    return record


def tuned_policy(
    design: Optional[str] = None, path: Union[str, os.PathLike, None] = None
) -> Union[LQRPolicy, GainPolicy]:
    """The tuned reference as a policy (50 A limit): the record's ``reference`` design, or
    ``design`` (``"lqr"`` or ``"gains"``).

    ``"lqr"`` is an :class:`~krang_env.control.policies.LQRPolicy` with the tuned ``Q`` (every
    override works, ``model_params`` included); ``"gains"`` a
    :class:`~krang_env.control.policies.GainPolicy` with the tuned ``K``.

    Raises:
        ValueError: ``design`` not in the record, or an LQR design whose recomputed gains
            differ from the stored ones (the file and the code disagree).
    """
    record = load_tuned(path)
    name = record["reference"] if design is None else design
    if name not in record["designs"]:
        raise ValueError(f"design must be one of {sorted(record['designs'])}, got {name!r}")
    entry = record["designs"][name]
    if entry.get("weights") is None:
        return GainPolicy(entry["K"])
    policy = LQRPolicy(Q=np.diag(entry["weights"]["Q_diag"]), R=[[entry["weights"]["R"]]])
    if not np.allclose(policy.gains, entry["K"], rtol=1e-6, atol=1e-9):
        raise ValueError(
            f"{path or TUNED_GAINS}: the stored K {entry['K']} is not the LQR gain {policy.gains.tolist()}"
        )
    return policy


# -- krang-env tune ------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(
        prog="krang-env tune",
        description="Search the linear feedback (LQR weights and raw gains) that keeps the most tuning episodes up "
        "at the least cost; report it on held-out seeds and write the record tuned_policy() loads.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--spaces", nargs="+", choices=SPACES, default=list(SPACES), help="search spaces to run")
    p.add_argument(
        "--episodes",
        type=int,
        default=64,
        help=f"episodes per tuning group, on tuning and held-out seeds, 1 to {MAX_EPISODES}",
    )
    p.add_argument("--maxiter", type=int, default=60, help=f"the most generations per search, 1 to {MAX_GENERATIONS}")
    p.add_argument("--popsize", type=int, default=10, help=f"candidates per generation / 4, 2 to {MAX_POPSIZE}")
    p.add_argument("--tol", type=float, default=0.01, help="SciPy's relative convergence tolerance")
    p.add_argument("--seed", type=int, default=0, help="the optimiser's seed")
    p.add_argument("--tuning-seed", type=int, default=TUNING_SEED, help="first episode seed of the tuning set")
    p.add_argument("--out", default=TUNED_GAINS, help="where to write the record (the shipped one: krang_env/...)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _choose(designs: Mapping[str, Mapping[str, Any]]) -> tuple[str, str]:
    """The reference and why: the LQR design unless raw gains keep more held-out episodes up
    by more than one episode in a hundred."""
    if "lqr" not in designs:
        return "gains", "the only design searched"
    if "gains" not in designs:
        return "lqr", "the only design searched"
    lqr, gains = designs["lqr"]["held_out"]["success_rate"], designs["gains"]["held_out"]["success_rate"]
    if gains > lqr + 0.01:
        return "gains", f"raw gains keep {gains:.1%} of the held-out episodes up, the LQR design {lqr:.1%}"
    return "lqr", (
        f"the LQR design keeps {lqr:.1%} of the held-out episodes up, raw gains {gains:.1%}: within one in a "
        "hundred, and an LQR design keeps its meaning under every scenario override (model_params included)"
    )


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``krang-env tune``: runs the searches, prints the table, writes ``--out``."""
    from krang_env.arguments import USER_ERRORS, user_error

    p = _parser()
    args = p.parse_args(argv)
    try:
        # Every argument and the output file are checked before minutes of search run.
        out = check_file(args.out, "--out")
        check_count("--episodes", args.episodes, 1, MAX_EPISODES)
        check_count("--maxiter", args.maxiter, 1, MAX_GENERATIONS)
        check_count("--popsize", args.popsize, 2, MAX_POPSIZE)
        check_count("--seed", args.seed, 0)
        if not (math.isfinite(args.tol) and args.tol > 0):
            raise ValueError(f"--tol must be a finite number > 0, got {args.tol}")
        check_disjoint(args.tuning_seed, HELD_OUT_SEED, args.episodes)
        check_within(TUNING, args.tuning_seed, MAX_EPISODES * len(TUNING_GROUPS), "--tuning-seed")
        return _run(args, out, argv)
    except USER_ERRORS as exc:
        return user_error(p.prog, exc)


def _run(args: argparse.Namespace, out: Path, argv: Optional[Sequence[str]]) -> int:
    """The searches of :func:`main`, its table and ``out``, written whole."""
    start = time.perf_counter()
    tuning = Objective(args.tuning_seed, args.episodes)
    held_out = Objective(HELD_OUT_SEED, args.episodes)
    results = {
        space: tune(
            space,
            objective=tuning,
            maxiter=args.maxiter,
            popsize=args.popsize,
            tol=args.tol,
            optimizer_seed=args.seed,
            progress=not args.no_progress,
        )
        for space in args.spaces
    }
    designs: dict[str, dict[str, Any]] = {}
    for space, r in results.items():
        designs[space] = {
            "K": r.gains.tolist(),
            "weights": r.weights,
            "search_point": r.x.tolist(),
            "tuning": tuning.report(r.gains),
            "held_out": held_out.report(r.gains),
            "generations": r.generations,
            "evaluations": r.evaluations,
            "stopped": r.stopped,
            "wall_s": round(r.wall_s, 1),
            "history": r.history,
        }
    reference, why = _choose(designs)
    q_identity = LQRPolicy().gains
    record = {
        "description": "A tuned linear reference for the comparison (krang_env.control.tune; docs/tuning.md).",
        "command": "krang-env tune " + " ".join(argv if argv is not None else sys.argv[1:]),
        "reference": reference,
        "reference_reason": why,
        "designs": designs,
        "q_identity": {
            "K": q_identity.tolist(),
            "tuning": tuning.report(q_identity),
            "held_out": held_out.report(q_identity),
        },
        "objective": "(falls + r / (1 + r)) / episodes, r = mean over groups of (mean cost of the episodes kept up "
        "/ the same for Q = I); cost = integral of s's + u^2 dt; lower is better",
        "tuning_groups": [
            {"name": g.name, "description": g.description, "episodes": args.episodes} for g in TUNING_GROUPS
        ],
        "tuning_seeds": tuning.seeds,
        "held_out_seeds": held_out.seeds,
        "optimizer": {
            "name": "scipy.optimize.differential_evolution",
            "seed": args.seed,
            "maxiter": args.maxiter,
            "popsize": args.popsize,
            "candidates_per_generation": args.popsize * 4,
            "tol": args.tol,
            "init": "sobol, with Q = I in the first population",
            "bounds": {"lqr": "log10 diag(Q) in [-3, 5], R = 1", "gains": [list(b) for b in GAIN_BOUNDS]},
        },
        "budget": f"at most (maxiter + 1) x popsize x 4 = {(args.maxiter + 1) * args.popsize * 4} candidates per "
        f"search, each over {len(TUNING_GROUPS)} x {args.episodes} episodes",
        "wall_s": round(time.perf_counter() - start, 1),
        "max_current_A": 50.0,
        "control_period_s": DEFAULT_CONTROL_PERIOD,
    }
    # The seed sets must not meet, whatever the arguments were.
    assert not {s for g in tuning.seeds for s in g} & {s for g in held_out.seeds for s in g}
    with atomic_file(out) as f:
        json.dump(record, f, indent=1)
        f.write("\n")
    print(_table(record))
    print(f"\nreference: {reference} ({why}); wrote {out} in {record['wall_s']:.0f} s")
    return 0


def _table(record: Mapping[str, Any]) -> str:
    rows = [("Q = I", record["q_identity"])] + [(name, d) for name, d in record["designs"].items()]
    lines = [
        "| design | K | objective (tuning) | success (tuning) | objective (held out) | success (held out) "
        "| cost / Q = I (held out) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, d in rows:
        k = ", ".join(f"{v:.4g}" for v in d["K"])
        t, h = d["tuning"], d["held_out"]
        lines.append(
            f"| {name} | [{k}] | {t['objective']:.4f} | {t['success_rate']:.1%} | {h['objective']:.4f} "
            f"| {h['success_rate']:.1%} | {h['cost_ratio_to_q_identity']:.2f} |"
        )
    return "\n".join(lines)
