"""The ``krang-env`` command: the demo (default), benchmarks, evaluation, the report."""

from __future__ import annotations

import argparse
import sys
from typing import Optional

COMMANDS = {
    "demo": "the report's LQR balancer under a kick, simulated and in the env (default)",
    "bench": "the speed benchmark table (see README)",
    "evaluate": "evaluate a policy on the report's scenarios",
    "reproduce": "regenerate the report's studies as figures and report.md",
}


def main(argv: Optional[list[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="krang-env",
        description="Krang, a two-wheeled balancing robot, as a Gymnasium environment.",
        epilog="\n".join(f"  {name:<10} {text}" for name, text in COMMANDS.items()),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("command", nargs="?", default="demo", choices=sorted(COMMANDS))
    parser.add_argument("args", nargs=argparse.REMAINDER, help="arguments of the command")
    ns = parser.parse_args(argv)
    if ns.command == "demo":
        from krang_env.demo import main as run_demo
        return run_demo(ns.args)
    if ns.command == "bench":
        from krang_env.bench import main as run_bench
        return run_bench(ns.args)
    if ns.command == "evaluate":
        from krang_env.evaluation import cli as run_evaluate
        return run_evaluate(ns.args)
    try:
        from krang_env.reproduce import main as run_reproduce
    except ImportError as err:
        print(f"krang-env reproduce needs matplotlib ({err}); install it with: pip install \"krang-env[plots]\"", file=sys.stderr)
        return 1
    return run_reproduce(ns.args)


if __name__ == "__main__":
    raise SystemExit(main())
