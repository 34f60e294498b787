#!/usr/bin/env python
"""The table of training runs behind the committed balancers, from their own records.

    python baselines/training_summary.py [FOLDER ...]

Reads each folder's ``krang.json`` (the training record ``baselines/train_sb3.py`` writes) and
``eval.json`` (its evaluation on 100 seeded nominal episodes, beside LQR's, and the learning
curve when training ran with ``--eval-freq``) and prints one markdown row per run: every
seed, in name order. Default folders: the shipped models and ``baselines/models/*``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from krang_env.arguments import ArgumentParser
from krang_env.learned import SETTINGS_FILE, SHIPPED_MODELS, read_settings, shipped_model_path

HERE = Path(__file__).resolve().parent

#: How the table names each library a balancer may come from (`krang.json`'s `library`).
LIBRARY_NAMES = {"sb3": "SB3", "rllib": "RLlib"}


def _folders(given: list[Path]) -> list[Path]:
    if given:
        return given
    shipped = [shipped_model_path(name) for name in SHIPPED_MODELS]
    return shipped + sorted(p.parent for p in (HERE / "models").glob("*/krang.json"))


def row(folder: Path) -> dict[str, Any]:
    """One run's figures."""
    settings = read_settings(folder)
    evaluation = json.loads((folder / "eval.json").read_text())
    first = evaluation.get("first_full_success")
    training = settings.training
    validation = evaluation.get("validation") or {}
    curve = evaluation.get("learning_curve") or []
    # The checkpoint that was saved: the best one, or with `--keep final` the curve's last.
    kept = curve[-1] if validation.get("kept") == "final" and curve else validation.get("best")
    return {
        "library": LIBRARY_NAMES[settings.library],
        "algo": settings.algo.upper(),
        "variant": _variant(settings),
        "env": settings.env_id,
        "decides every": f"{settings.decision_period * 1e3:g} ms",
        "seed": training["seed"],
        "steps": f"{training['timesteps']:,}",
        "train wall": f"{training['wall_s']:.0f} s",
        "steps/s": training.get("steps_per_s", "–"),  # RLlib's record has no rate
        "first 100 %": "never" if first is None else f"{first['timesteps']:,} steps, {first['train_wall_s']:.0f} s",
        "nominal up": f"{evaluation['policy']['success_rate']:.0%}",
        "cost": f"{evaluation['policy']['cost_mean']:.0f}",
        "LQR cost": f"{evaluation['LQR']['cost_mean']:.0f}",
        "validation: start": f"{curve[0]['success_rate']:.0%}" if curve and curve[0]["timesteps"] == 0 else "",
        "validation: kept": ""
        if kept is None
        else f"{kept['success_rate']:.0%} at {kept['timesteps']:,} steps ({validation.get('kept', 'best')})",
    }


def _variant(settings: Any) -> str:
    """How the run differs from a plain policy: a residual's reference, a smoothness term, an
    observation history."""
    parts = []
    if settings.residual is not None:
        parts.append(f"residual on {settings.residual['reference']}")
    smoothness = settings.training.get("smoothness") or 0.0
    if smoothness:
        parts.append(f"smoothness {smoothness:g}{settings.smoothness_norm_label}")
    if settings.observation_history > 1:
        parts.append(f"history {settings.observation_history}")
    return ", ".join(parts) or "plain"


def parse_args(argv: list[str]) -> argparse.Namespace:
    """The folders to read; a folder without a training record is refused (one line, exit 2)."""
    p = ArgumentParser(
        prog="python baselines/training_summary.py",
        description="The table of training runs behind the committed balancers, from their own records.",
    )
    p.add_argument(
        "folders",
        nargs="*",
        type=Path,
        help="folders written by baselines/train_sb3.py or train_rllib.py [default: the shipped models and "
        "baselines/models/*]",
    )
    args = p.parse_args(argv)
    for folder in args.folders:
        for name in (SETTINGS_FILE, "eval.json"):
            if not (folder / name).is_file():
                p.error(f"{folder} has no {name}: not a folder written by a training script")
    return args


def main(argv: list[str]) -> int:
    rows = [row(f) for f in _folders(parse_args(argv).folders)]
    if not rows:
        print("no trained balancers found", file=sys.stderr)
        return 1
    keys = list(rows[0])
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for r in sorted(rows, key=lambda r: (r["env"], r["decides every"], r["library"], r["algo"], r["seed"])):
        print("| " + " | ".join(str(r[k]) for k in keys) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
