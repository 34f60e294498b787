#!/usr/bin/env python
"""The benchmark: LQR, LQG and every trained balancer of ``baselines/models/`` over the full
scenario suite, with intervals over training seeds and episodes.

    python baselines/compare.py                       # writes baselines/results/
    python baselines/compare.py --models runs/sac_s0 --suite quick --out /tmp/cmp

It is ``krang-env compare`` (:mod:`krang_env.studies.comparison.cli`) with the benchmark's defaults:
the shipped balancers and every model folder under ``baselines/models/`` (three training
seeds per algorithm and decision period), the ``full`` suite, 20 episodes per scenario and member, and
``baselines/results/`` as the output folder.
"""

from __future__ import annotations

from pathlib import Path

from krang_env.learned import SHIPPED_MODELS
from krang_env.studies.comparison.cli import main

HERE = Path(__file__).resolve().parent


def models() -> list[str]:
    """The shipped balancers (training seed 0 at 2 ms), then every one committed under
    ``baselines/models/``, in name order."""
    return list(SHIPPED_MODELS) + sorted(str(p.parent) for p in (HERE / "models").glob("*/krang.json"))


if __name__ == "__main__":
    raise SystemExit(main(prog="baselines/compare.py", models=models(), out=str(HERE / "results"), suite="full"))
