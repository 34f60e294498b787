"""The ``krang-env`` command: the demo (default), benchmarks, evaluation, the report."""

from __future__ import annotations

import argparse
import contextlib
import sys
import warnings
from collections.abc import Iterator
from typing import Optional

from krang_env.arguments import ArgumentParser, user_error
from krang_env.extras import install_hint

COMMANDS = {
    "demo": "the report's LQR balancer under a kick, simulated and in the env",
    "bench": "where the speed benchmark lives (python benches/bench.py in a source checkout)",
    "evaluate": "evaluate a policy on the report's scenarios",
    "compare": "LQR (Q = I and tuned) and LQG against the learned balancers (PPO, SAC, TD3), with tables and "
    "plots (default; needs the sb3 extra)",
    "tune": "search the linear feedback that does best on a tuning set (the comparison's 'LQR (tuned)')",
    "reproduce": "regenerate the report's studies as figures and report.md",
}


def run_bench(args: list[str]) -> int:
    """The speed benchmark is not part of the package (it needs a source checkout, cargo and
    its sibling scripts): say in one line where it lives, exit status 2."""
    del args
    return user_error(
        "krang-env bench",
        ValueError(
            "the speed benchmark lives in the source checkout, not in the package: run "
            "`python benches/bench.py --help` there"
        ),
    )


@contextlib.contextmanager
def one_line_warnings(prog: str = "krang-env") -> Iterator[None]:
    """Within the block, a warning prints as one line, ``<prog>: warning: <message>``, on
    stderr (not Python's two lines with the file and the source line); restored after."""

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        print(f"{prog}: warning: {message}", file=sys.stderr if file is None else file)

    with warnings.catch_warnings():
        warnings.showwarning = show
        yield


def main(argv: Optional[list[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = ArgumentParser(
        prog="krang-env",
        description="Krang, a two-wheeled balancing robot, as a Gymnasium environment.",
        epilog="\n".join(f"  {name:<10} {text}" for name, text in COMMANDS.items()),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("command", nargs="?", default="compare", choices=sorted(COMMANDS))
    parser.add_argument("args", nargs=argparse.REMAINDER, help="arguments of the command")
    ns = parser.parse_args(argv)
    try:
        with one_line_warnings():
            return _run(ns.command, ns.args)
    except ImportError as err:
        hint = install_hint(err, f"krang-env {ns.command}")
        if hint is None:
            raise
        print(hint, file=sys.stderr)
        return 1


def _run(command: str, args: list[str]) -> int:
    if command == "demo":
        from krang_env.demo import main as run_demo

        return run_demo(args)
    if command == "bench":
        return run_bench(args)
    if command == "evaluate":
        from krang_env.evaluation import cli as run_evaluate

        return run_evaluate(args)
    if command == "compare":
        from krang_env.studies.comparison.cli import main as run_compare

        return run_compare(args)
    if command == "tune":
        from krang_env.control.tune_cli import main as run_tune

        return run_tune(args)
    from krang_env.studies.reproduce import main as run_reproduce

    return run_reproduce(args)


if __name__ == "__main__":
    raise SystemExit(main())
