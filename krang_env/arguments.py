"""The command line's argument parser: argparse, with every error on one line.

argparse reports a bad argument with its usage block and then the error, several lines in
all; the project's commands report every error in one line with exit status 2, so that a
script or a CI log shows the cause where a user looks first. :class:`ArgumentParser` keeps
everything else of argparse, its ``--help`` included, and its subparsers are of the same
class.
"""

from __future__ import annotations

import argparse
import sys
from typing import NoReturn

__all__ = ["USER_ERRORS", "ArgumentParser", "check_evaluation_episodes", "user_error"]


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose :meth:`error` prints one line and exits with 2."""

    def error(self, message: str) -> NoReturn:
        # One line: the message may hold argparse's own line breaks (a list of choices).
        text = " ".join(message.split())
        self.exit(2, f"{self.prog}: error: {text} (see {self.prog} --help)\n")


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
