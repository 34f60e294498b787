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

import json
import math
import os
import sys
import time
from dataclasses import dataclass
from importlib import resources
from typing import Any, Optional, Union

import numpy as np
from numpy.typing import NDArray

from krang_env.checks import check_count
from krang_env.control.policies import GainPolicy, LQRPolicy
from krang_env.control.tuning_set import (
    GAIN_BOUNDS,
    HELD_OUT_SEED,
    LQR_BOUNDS,
    MAX_EPISODES,
    SPACES,
    TUNING_GROUPS,
    TUNING_SEED,
    Evaluation,
    Objective,
    TuningGroup,
    check_disjoint,
    episode_seeds,
    gains_of,
)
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
    "tune",
    "tuned_policy",
]

#: The most generations a search may run: 160 times the default, far past convergence.
MAX_GENERATIONS = 10_000


#: The largest ``popsize`` (``popsize * 4`` candidates a generation): each candidate's episodes
#: are envs of one native rollout, and 4000 candidates of 64 episodes in 4 groups already make
#: a million envs.
MAX_POPSIZE = 1000


#: The shipped result of ``krang-env tune`` (see docs/tuning.md).
TUNED_GAINS = "tuned_gains.json"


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
