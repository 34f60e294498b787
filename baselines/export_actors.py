#!/usr/bin/env python
"""Write ``actor.npz`` (the deterministic actor as NumPy layers) into trained SB3 balancers'
folders, so that :func:`krang_env.learned.load` reads them without unpickling anything.

Example::

    python baselines/export_actors.py --trust-pickle runs/sac_s0 runs/td3_s0

Without folders it exports the committed ones: ``krang_env/models/*`` and
``baselines/models/*`` (RLlib exports have their actor already). Exporting loads each
``model.zip`` and ``vecnormalize.pkl`` through Stable-Baselines3, which unpickles them: that
runs code from the files, so export only folders from a source you trust, and say so with
``--trust-pickle``. Each folder's actor is checked against SB3's deterministic ``predict``;
the largest difference is printed. Rerunning it rewrites the same arrays.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

from krang_env.arguments import ArgumentParser

ROOT = Path(__file__).resolve().parent.parent


def committed_folders() -> list[Path]:
    """The SB3 balancers committed to the repository."""
    folders = sorted((ROOT / "krang_env" / "models").glob("*/model.zip"))
    folders += sorted((ROOT / "baselines" / "models").glob("*/model.zip"))
    return [path.parent for path in folders]


def main(argv: Optional[list[str]] = None) -> int:
    p = ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("folders", nargs="*", type=Path, help="trained balancers' folders [default: the committed ones]")
    p.add_argument(
        "--trust-pickle",
        action="store_true",
        help="required: the folders' pickles are loaded, which runs code from them (only for trusted sources)",
    )
    args = p.parse_args(argv)
    if not args.trust_pickle:
        p.error("exporting unpickles model.zip and vecnormalize.pkl; pass --trust-pickle for folders you trust")
    try:
        from krang_env.integrations.sb3.export import export_actor
        from krang_env.learned import ModelError
    except ImportError as exc:
        print(f'export_actors.py: {exc} (pip install "krang-env[sb3]")', file=sys.stderr)
        return 2
    for folder in args.folders or committed_folders():
        try:
            worst = export_actor(folder, trust_pickle=True)
        except (ModelError, OSError) as exc:
            print(f"export_actors.py: {exc}", file=sys.stderr)
            return 2
        print(f"{folder}: actor.npz written; largest difference from SB3's predict {worst:.2g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
