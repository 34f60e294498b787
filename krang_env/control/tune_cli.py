"""``krang-env tune``: both searches, Q = I and both results on the tuning and the held-out
seeds, and the JSON that :func:`krang_env.control.tune.tuned_policy` loads.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Optional

from krang_env._core import DEFAULT_CONTROL_PERIOD
from krang_env.arguments import ArgumentParser
from krang_env.checks import check_count
from krang_env.control.policies import LQRPolicy
from krang_env.control.tune import MAX_GENERATIONS, MAX_POPSIZE, TUNED_GAINS, tune
from krang_env.control.tuning_set import (
    GAIN_BOUNDS,
    HELD_OUT_SEED,
    MAX_EPISODES,
    SPACES,
    TUNING_GROUPS,
    TUNING_SEED,
    Objective,
    check_disjoint,
)
from krang_env.outputs import atomic_file, check_file
from krang_env.seeds import TUNING, check_within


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
