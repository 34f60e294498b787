"""The ``krang-env`` command: the demo (default), benchmarks, evaluation, the report."""

from __future__ import annotations

import argparse
import contextlib
import runpy
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Optional

from krang_env.arguments import ArgumentParser
from krang_env.extras import install_hint

COMMANDS = {
    "demo": "the report's LQR balancer under a kick, simulated and in the env",
    "bench": "the speed benchmark of a source checkout (benches/bench.py)",
    "evaluate": "evaluate a policy on the report's scenarios",
    "compare": "LQR (Q = I and tuned) and LQG against the learned balancers (PPO, SAC, TD3), with tables and "
    "plots (default; needs the sb3 extra)",
    "tune": "search the linear feedback that does best on a tuning set (the comparison's 'LQR (tuned)')",
    "reproduce": "regenerate the report's studies as figures and report.md",
}


#: What a command reports as one line on stderr and exit status 2: a bad argument, input file
#: or output path (``ModelError`` and ``OutputError`` are ValueErrors). Every command catches
#: exactly these, through :func:`user_error`; anything else is a bug and keeps its traceback.
USER_ERRORS: tuple[type[BaseException], ...] = (KeyError, ValueError, TypeError, OSError)


def user_error(prog: str, err: BaseException) -> int:
    """Print ``err`` as one line, ``<prog>: error: <message>``, on stderr; returns 2."""
    message = err.args[0] if isinstance(err, KeyError) and err.args else err
    text = " ".join(str(message).split("\n"))
    print(f"{prog}: error: {text}", file=sys.stderr)
    return 2


def check_evaluation_episodes(episodes: int, seed: int) -> None:
    """``--episodes`` and ``--seed`` of ``evaluate`` and ``compare``: episode ``i`` of a
    scenario is seeded ``seed + i``, and every seed must lie among the evaluation seeds (which
    no tuning, validation or training uses), so ``--episodes`` is at most their number.

    Raises:
        ValueError: either out of range (the message names the argument and the range).
    """
    from krang_env.checks import check_count
    from krang_env.seeds import EVALUATION, check_within

    check_count("--episodes", episodes, 1, EVALUATION.stop - EVALUATION.start)
    check_within(EVALUATION, seed, episodes, "--seed")


def run_bench(args: list[str]) -> int:
    """Runs benches/bench.py of the checkout the package was installed from (editable installs
    keep the package in it); the benchmark is not part of the installed package."""
    script = Path(__file__).resolve().parent.parent / "benches" / "bench.py"
    if not script.is_file():
        print(
            "krang-env bench: the benchmark lives in the source checkout (benches/bench.py), which "
            "this installation does not come from; clone the repository, `pip install -e .` there "
            "and run `python benches/bench.py`",
            file=sys.stderr,
        )
        return 2
    sys.path.insert(0, str(script.parent))  # bench.py imports its sibling modules
    return runpy.run_path(str(script), run_name="krang_bench")["main"](args, prog="krang-env bench")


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
        from krang_env.comparison.cli import main as run_compare

        return run_compare(args)
    if command == "tune":
        from krang_env.tune import main as run_tune

        return run_tune(args)
    from krang_env.reproduce import main as run_reproduce

    return run_reproduce(args)


if __name__ == "__main__":
    raise SystemExit(main())
