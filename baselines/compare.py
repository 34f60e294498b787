#!/usr/bin/env python
"""The benchmark: LQR, LQG, MPC and the trained balancer families of ``baselines/models/`` over
the full scenario suite, with intervals over training seeds and episodes.

    python baselines/compare.py                       # writes baselines/results/
    python baselines/compare.py --models runs/sac_s0 --suite quick --out /tmp/cmp

It is ``krang-env compare`` (:mod:`krang_env.studies.comparison.cli`) with the benchmark's defaults:
the shipped balancers and the committed seeds of the benchmark's families (:data:`FAMILIES`),
the ``full`` suite, 20 episodes per scenario and member, and ``baselines/results/`` as the output
folder. The other folders under ``baselines/models/`` are studies (noisy and realistic training,
the smoothness term, the residual TD3 that kept its reference), each run through the suite by its
own command in ``docs/benchmark.md``; ``--models`` names any set.
"""

from __future__ import annotations

import re
from pathlib import Path

from krang_env.learned import SHIPPED_MODELS
from krang_env.studies.comparison.cli import main

HERE = Path(__file__).resolve().parent

#: The benchmark's families, as the folder names of their committed seeds: the three algorithms
#: at 2 ms and 20 ms, RLlib's PPO at 20 ms, the residual SAC on LQR (tuned) and the PPO trained on
#: HardKicks. Seed 0 of each 2 ms family (and of the residual SAC) ships inside the package.
FAMILIES = re.compile(r"(ppo|sac|td3)(_20ms)?_s\d+|rllib_ppo_20ms_s\d+|sac_residual_s\d+|ppo_hardkicks_s\d+")


def models() -> list[str]:
    """The shipped balancers, then the committed seeds of :data:`FAMILIES` under
    ``baselines/models/``, in name order."""
    folders = sorted(p.parent for p in (HERE / "models").glob("*/krang.json"))
    return list(SHIPPED_MODELS) + [str(f) for f in folders if FAMILIES.fullmatch(f.name)]


if __name__ == "__main__":
    raise SystemExit(main(prog="baselines/compare.py", models=models(), out=str(HERE / "results"), suite="full"))
