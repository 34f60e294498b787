#!/usr/bin/env python
"""Train a learned balancer for Krang with Stable-Baselines3, from the zoo hyperparameters.

Example::

    python baselines/train_sb3.py --algo sac --env KrangBalance-v0 --seed 0 --out runs/sac_s0

The hyperparameters come from ``baselines/hyperparams/<algo>.yml`` (rl-baselines3-zoo's
format, keyed by env id; ``--conf-file`` names another). The recipe, the wrappers and what
the output folder holds are :mod:`krang_env.training.sb3`'s; this script only
supplies the folder of hyperparameter files beside it.
"""

import sys
from pathlib import Path

try:
    from krang_env.training.sb3 import main
except ImportError:  # pragma: no cover - the message is the point
    sys.exit('train_sb3.py needs Stable-Baselines3 and PyYAML: pip install "krang-env[sb3]"')

HYPERPARAMS = Path(__file__).resolve().parent / "hyperparams"

if __name__ == "__main__":
    main(hyperparams=HYPERPARAMS)
