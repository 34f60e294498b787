"""``krang-env compare``: learned balancers against LQR (Q = I and tuned) and LQG, tables and plots."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from typing import Optional

from krang_env.comparison.runner import compare, learned_controllers, reference_controllers
from krang_env.comparison.suite import SUITES
from krang_env.comparison.suite import suite as suite_check
from krang_env.learned import SHIPPED_MODELS, ModelError


def parser(
    prog: str = "krang-env compare",
    models: Sequence[str] = SHIPPED_MODELS,
    out: str = "comparison",
    suite: str = "quick",
) -> argparse.ArgumentParser:
    """The command's options; ``models``, ``out`` and ``suite`` are its defaults
    (``baselines/compare.py`` gives its own)."""
    p = argparse.ArgumentParser(
        prog=prog,
        description="Run LQR (Q = I and tuned), LQG and learned balancers over the same seeded scenarios; print a "
        "markdown table and write it, CSVs and plots.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--models",
        nargs="*",
        default=list(models),
        help="learned balancers: shipped names (ppo, sac, td3, always the shipped models) or folders written by "
        "baselines/train_sb3.py or baselines/train_rllib.py (as paths: ./ppo for a local folder named ppo)",
    )
    p.add_argument(
        "--suite",
        choices=sorted(SUITES),
        default=suite,
        help="scenario groups: quick (one or two hard cases each) or full",
    )
    p.add_argument(
        "--scenarios", nargs="+", default=None, help="run these scenarios (each its own group) instead of a suite"
    )
    p.add_argument("--episodes", type=int, default=20, help="episodes per scenario and controller")
    p.add_argument("--seed", type=int, default=0, help="episode i of a scenario is seeded seed + scenario seed + i")
    p.add_argument("--out", default=out, help="folder for comparison.md, the CSVs and the plots")
    p.add_argument("--no-robustness", action="store_true", help="skip the largest-kick and largest-tilt search")
    p.add_argument("--no-plots", action="store_true", help="write no figures (no matplotlib needed)")
    return p


def main(argv: Optional[Sequence[str]] = None, **defaults) -> int:
    """Runs the command; returns the exit status (errors are one line on stderr)."""
    p = parser(**defaults)
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.seed < 0:
        p.error(f"--seed must be >= 0, got {args.seed}")
    try:
        learned = learned_controllers(args.models)
    except (ModelError, ImportError) as exc:
        print(f"{p.prog}: {exc}", file=sys.stderr)
        return 2
    periods = {c.policy.action_repeat for c in learned}
    controllers = reference_controllers(periods) + learned
    start = time.perf_counter()
    suite = {name: (name,) for name in args.scenarios} if args.scenarios else args.suite
    try:
        suite_check(suite)
    except (KeyError, ValueError) as exc:
        print(f"{p.prog}: {exc.args[0] if exc.args else exc}", file=sys.stderr)
        return 2
    result = compare(
        controllers,
        suite=suite,
        episodes=args.episodes,
        seed=args.seed,
        robustness=not args.no_robustness,
        progress=True,
    )
    paths = result.write(args.out)
    if not args.no_plots:
        try:
            from krang_env.comparison.plots import plot_all

            paths.update(plot_all(result, args.out))
        except ImportError as exc:
            print(f"{p.prog}: no plots: {exc}", file=sys.stderr)
    print(result.to_markdown())
    print(
        f"\n{len(controllers)} controllers in {time.perf_counter() - start:.1f} s; "
        f"wrote {', '.join(sorted(paths.values()))}"
    )
    return 0
