"""``python -m krang_env.evaluation``: the ``krang-env evaluate`` command."""

import sys

from krang_env.evaluation.cli import cli

sys.exit(cli())
