"""``krang-env evaluate``: evaluate a policy on the scenarios and print a markdown table."""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence
from typing import Optional

from krang_env._core import MAX_NUM_THREADS
from krang_env.arguments import ArgumentParser
from krang_env.checks import check_count
from krang_env.evaluation.harness import evaluate, make_policy
from krang_env.evaluation.scenarios import SCENARIOS, names
from krang_env.learned import SHIPPED_MODELS
from krang_env.outputs import check_file

__all__ = ["cli"]


def _parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog="krang-env evaluate",
        description="Evaluate a policy on the report's section-4 scenarios and print a markdown table.",
    )
    parser.add_argument(
        "--policy",
        default="lqr",
        help=f"lqr, lqg, a shipped learned balancer ({', '.join(SHIPPED_MODELS)}), a folder written by "
        "baselines/train_sb3.py or train_rllib.py (./ppo for a local folder of a shipped name), or, with "
        "--trust-pickle, an RLlib checkpoint or an SB3 model .zip (default: lqr)",
    )
    parser.add_argument(
        "--trust-pickle",
        action="store_true",
        help="allow loading an RLlib checkpoint or a bare SB3 .zip and its VecNormalize pickle: these are "
        "pickles, which run code when loaded, so use this only for files from a source you trust",
    )
    parser.add_argument(
        "--vecnormalize",
        default=None,
        help="VecNormalize pickle of a bare SB3 model, with --trust-pickle (default: vecnormalize.pkl beside "
        "the .zip, if any)",
    )
    parser.add_argument(
        "--action-bound",
        type=float,
        default=None,
        metavar="A",
        help="current an action of 1 stands for, for SB3 models acting in [-1, 1] "
        "(default: 50 A when the model's action space is Box(-1, 1))",
    )
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--scenarios", nargs="+", metavar="NAME", help="scenario names (default: all)")
    which.add_argument("--group", metavar="SECTION", help="the scenarios of a section, e.g. 4.2 or 4.8")
    parser.add_argument("--episodes", type=int, default=8, help="episodes per scenario, 1 to 10000 (default: 8)")
    parser.add_argument("--seed", type=int, default=0, help="first seed (default: 0)")
    parser.add_argument("--num-threads", type=int, default=None, help="native threads (default: automatic)")
    parser.add_argument(
        "--ray",
        nargs="?",
        const=True,
        default=None,
        metavar="ADDRESS",
        help="run one Ray task per scenario: on a local Ray without ADDRESS, else on the cluster at "
        "ADDRESS (auto, HOST:6379 or ray://HOST:10001); needs krang-env[rllib]",
    )
    parser.add_argument("--csv", metavar="PATH", help="also write the results as CSV")
    parser.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="show a progress bar (default: on a terminal, for more than a few scenarios)",
    )
    parser.add_argument("--list", action="store_true", help="list the scenarios and exit")
    return parser


def _names_a_balancer(spec: str) -> bool:
    """Whether ``spec`` is a trained balancer (whose loading warns once, later, of a local
    path a shipped name shadows)."""
    from krang_env.learned import balancer_folder

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return balancer_folder(spec) is not None


def cli(argv: Optional[Sequence[str]] = None) -> int:
    """``krang-env evaluate --policy lqr|lqg|PATH.zip [--scenarios NAME ...|--group 4.2]
    [--episodes 8] [--seed 0] [--csv out.csv]``: prints the markdown table; returns the exit
    status (0, or 2 for a bad argument). ``argv`` excludes the program name; a leading
    ``"evaluate"`` is skipped."""
    args_in = list(sys.argv[1:] if argv is None else argv)
    if args_in[:1] == ["evaluate"]:
        args_in = args_in[1:]
    parser = _parser()
    args = parser.parse_args(args_in)
    if args.list:
        from krang_env.evaluation.scenarios import markdown_table

        print(markdown_table())
        return 0
    from krang_env.arguments import USER_ERRORS, check_evaluation_episodes, user_error

    prog = "krang-env evaluate"
    try:
        if args.num_threads is not None:
            check_count("--num-threads", args.num_threads, 1, MAX_NUM_THREADS)
        if args.group is not None and not args.group.strip(". "):
            raise ValueError("--group is empty; give a section such as 4.2 (or leave --group out for all)")
        csv_path = None if args.csv is None else check_file(args.csv, "--csv")
        check_evaluation_episodes(args.episodes, args.seed)
        selected = names(args.group) if args.group is not None else (args.scenarios or None)
        if (args.action_bound is not None or args.vecnormalize) and _names_a_balancer(args.policy):
            raise ValueError(
                f"--action-bound and --vecnormalize are for a bare SB3 model; {args.policy} carries its own "
                "action scale and observation statistics in its krang.json"
            )
        bound = "auto" if args.action_bound is None else args.action_bound
        policy = make_policy(
            args.policy, vecnormalize=args.vecnormalize, action_bound=bound, trust_pickle=args.trust_pickle
        )
        # Long runs show their progress on a terminal unless asked not to.
        progress = (
            args.progress
            if args.progress is not None
            else (sys.stderr.isatty() and len(selected if selected is not None else SCENARIOS) > 4)
        )
        results = evaluate(
            policy,
            selected,
            episodes=args.episodes,
            seed=args.seed,
            num_threads=args.num_threads,
            progress=progress,
            ray=args.ray,
        )
        if csv_path is not None:
            results.to_csv(csv_path)
    except ImportError as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return 2
    except USER_ERRORS as err:
        return user_error(prog, err)
    print(results.to_markdown())
    print(f"\n{len(results)} scenarios x {results.episodes} episodes, seed {results.seed}, {results.wall_s:.1f} s")
    return 0
