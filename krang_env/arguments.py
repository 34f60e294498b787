"""The command line's argument parser: argparse, with every error on one line.

argparse reports a bad argument with its usage block and then the error, several lines in
all; the project's commands report every error in one line with exit status 2, so that a
script or a CI log shows the cause where a user looks first. :class:`ArgumentParser` keeps
everything else of argparse, its ``--help`` included, and its subparsers are of the same
class.
"""

from __future__ import annotations

import argparse
from typing import NoReturn

__all__ = ["ArgumentParser"]


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose :meth:`error` prints one line and exits with 2."""

    def error(self, message: str) -> NoReturn:
        # One line: the message may hold argparse's own line breaks (a list of choices).
        text = " ".join(message.split())
        self.exit(2, f"{self.prog}: error: {text} (see {self.prog} --help)\n")
