"""``krang-env compare``: learned balancers against LQR (Q = I and tuned) and LQG, tables and plots."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from typing import Optional

from krang_env.arguments import ArgumentParser
from krang_env.learned import SHIPPED_MODELS
from krang_env.outputs import check_folder, staged_outputs
from krang_env.studies.comparison.robustness import REALISM_SEARCHES
from krang_env.studies.comparison.runner import (
    MPC_SEARCHES,
    OUTPUT_FILES,
    REFERENCES,
    compare,
    learned_controllers,
    reference_controllers,
)
from krang_env.studies.comparison.suite import SUITES
from krang_env.studies.comparison.suite import suite as suite_check


def parser(
    prog: str = "krang-env compare",
    models: Sequence[str] = SHIPPED_MODELS,
    out: str = "comparison",
    suite: str = "quick",
) -> argparse.ArgumentParser:
    """The command's options; ``models``, ``out`` and ``suite`` are its defaults
    (``baselines/compare.py`` gives its own)."""
    p = ArgumentParser(
        prog=prog,
        description="Run LQR (Q = I and tuned), LQG and learned balancers over the same seeded scenarios; print a "
        "markdown table and write it, CSVs and plots.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--models",
        nargs="*",
        default=list(models),
        help=f"learned balancers: shipped names ({', '.join(SHIPPED_MODELS)}, always the shipped models) or folders "
        "written by "
        "baselines/train_sb3.py or baselines/train_rllib.py (as paths: ./ppo for a local folder named ppo)",
    )
    p.add_argument(
        "--suite",
        choices=sorted(SUITES),
        default=suite,
        help="scenario groups: quick (one or two hard cases each), full, or realism (latency, motor supply, "
        "sensors: the robot as built)",
    )
    p.add_argument(
        "--scenarios", nargs="+", default=None, help="run these scenarios (each its own group) instead of a suite"
    )
    p.add_argument(
        "--references",
        nargs="+",
        choices=REFERENCES,
        default=list(REFERENCES),
        help="the designed references: lqr (Q = I), tuned, lqg and mpc (whose robustness searches take minutes: "
        "every saturated step is a QP solve)",
    )
    p.add_argument(
        "--mpc-searches",
        nargs="*",
        choices=("kick", "tilt", "noise", *REALISM_SEARCHES),
        default=None,
        help="the MPC's robustness searches [default: kick and tilt with --suite full, none otherwise: each takes "
        "minutes, and those of the realism suite far longer, as a large latency keeps the limit active]",
    )
    p.add_argument("--episodes", type=int, default=20, help="episodes per scenario and controller, 1 to 10000")
    p.add_argument("--seed", type=int, default=0, help="episode i of a scenario is seeded seed + scenario seed + i")
    p.add_argument("--out", default=out, help="folder for comparison.md, the CSVs and the plots")
    p.add_argument(
        "--no-robustness",
        action="store_true",
        help="skip the searches of what each controller survives (kick, tilt, noise; latency, voltage, encoder)",
    )
    p.add_argument("--no-plots", action="store_true", help="write no figures (no matplotlib needed)")
    return p


def main(argv: Optional[Sequence[str]] = None, **defaults) -> int:
    """Runs the command; returns the exit status (errors are one line on stderr, exit 2,
    and the output folder is checked before anything runs)."""
    from krang_env.arguments import USER_ERRORS, check_evaluation_episodes, user_error

    p = parser(**defaults)
    args = p.parse_args(argv)
    try:
        # The episode seeds lie among the evaluation seeds, as evaluate checks them, before anything runs.
        check_evaluation_episodes(args.episodes, args.seed)
        out = check_folder(args.out, "--out")
        learned = learned_controllers(args.models)
        suite = {name: (name,) for name in args.scenarios} if args.scenarios else args.suite
        suite_check(suite)
    except ImportError as exc:
        print(f"{p.prog}: {exc}", file=sys.stderr)
        return 2
    except USER_ERRORS as exc:
        return user_error(p.prog, exc)
    periods = {c.policy.action_repeat for c in learned}
    # The MPC's searches take minutes (its saturated steps are QP solves): the quick suite, the
    # command's default, leaves them out unless asked; the full benchmark runs them.
    mpc_searches = args.mpc_searches
    if mpc_searches is None:
        mpc_searches = MPC_SEARCHES if args.suite == "full" and not args.scenarios else ()
    controllers = reference_controllers(periods, args.references, mpc_searches) + learned
    start = time.perf_counter()
    try:
        result = compare(
            controllers,
            suite=suite,
            episodes=args.episodes,
            seed=args.seed,
            robustness=not args.no_robustness,
            progress=True,
        )
        with staged_outputs(out, OUTPUT_FILES) as staging:
            result.write(staging)
            if not args.no_plots:
                try:
                    from krang_env.studies.comparison.plots import plot_all

                    plot_all(result, staging)
                except ImportError as exc:
                    print(f"{p.prog}: no plots: {exc}", file=sys.stderr)
            names = sorted(item.name for item in staging.iterdir())
    except USER_ERRORS as exc:
        return user_error(p.prog, exc)
    print(result.to_markdown())
    print(
        f"\n{len(controllers)} controllers in {time.perf_counter() - start:.1f} s; "
        f"wrote {', '.join(str(out / name) for name in names)}"
    )
    return 0
