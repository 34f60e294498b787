#!/usr/bin/env python
"""The targets a learned balancer has to meet to earn its place, checked seed by seed on the
benchmark's last run.

    python baselines/targets.py [--results baselines/results]

Reads the run's episodes (``runs.csv``) and robustness searches (``robustness.csv``), both
written by ``python baselines/compare.py``, and prints one markdown row per learned member, then
one per family (a family meets a target when every one of its seeds does). The targets, on the
full suite with the 50 A limit:

* **kick**: the largest 0.1 s kick kept up from rest is at least 90 % of the physical bound;
* **plant, COM**: every episode up in each plant-error scenario that some linear reference
  (:data:`LINEAR`) keeps wholly up, and in every COM-bias scenario;
* **noise**: at least 95 % of the 2° and 5° phi-noise episodes up, without a Kalman filter;
* **nominal cost**, **chatter**: on the nominal episodes both keep up, the IQM of the
  per-episode cost ratio to LQR (Q = I) at most 1 (x out, as the comparison's paired cost),
  and the IQM chatter at most twice LQR (Q = I)'s;
* for a residual policy, beside its reference LQR (tuned): **≥ tuned** (no group's share kept
  up below the reference's), **cheaper than tuned** (the nominal paired cost ratio to it below
  1) and **x back** (a larger share than the reference's of the 2 kN kick's episodes end with x
  back within 0.1 m).

A cell holds the measured figure and "✓" or "✗"; "–" where nothing was kept up to measure.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from krang_env.arguments import ArgumentParser
from krang_env.studies.comparison.runner import REFERENCE_FAMILY
from krang_env.studies.comparison.stats import iqm

HERE = Path(__file__).resolve().parent

#: The reference of a residual family, and of its own targets.
TUNED = "LQR (tuned)"
#: The designed references that are linear feedback (MPC is not: it acts on its constraint).
LINEAR = (REFERENCE_FAMILY, TUNED, "LQG", "LQR (Q = I, 20 ms)")
#: Every designed reference; the other rows of a run are learned members.
REFERENCES = (*LINEAR, "MPC")
KICK_SHARE = 0.90
NOISE_SHARE = 0.95
NOISE_SCENARIOS = ("noise_2deg", "noise_5deg")
CHATTER_FACTOR = 2.0
X_RETURN_SCENARIO = "impulse_2000N_saturated"
TARGETS = ("kick", "plant, COM", "noise", "nominal cost", "chatter")
RESIDUAL_TARGETS = ("≥ tuned", "cheaper than tuned", "x back")


@dataclass(frozen=True)
class Episode:
    group: str
    scenario: str
    seed: int
    success: bool
    cost_no_x: float
    chatter: float
    x_returned: bool


@dataclass(frozen=True)
class Check:
    """One target's figure for one member, and whether it is met (``None``: nothing to measure)."""

    text: str
    met: bool | None

    def cell(self) -> str:
        return self.text if self.met is None else f"{self.text} {'✓' if self.met else '✗'}"


def read_runs(path: Path) -> tuple[dict[str, list[Episode]], dict[str, str]]:
    """Each row label's episodes, and each learned member's family."""
    episodes: dict[str, list[Episode]] = defaultdict(list)
    family: dict[str, str] = {}
    with path.open(newline="") as f:
        for r in csv.DictReader(f):
            episodes[r["label"]].append(
                Episode(
                    group=r["group"],
                    scenario=r["scenario"],
                    seed=int(r["episode_seed"]),
                    success=r["success"] == "True",
                    cost_no_x=float(r["cost_no_x"]),
                    chatter=float(r["chatter"]),
                    x_returned=math.isfinite(float(r["x_return_time"])),
                )
            )
            if r["family"] not in REFERENCES:
                family[r["label"]] = r["family"]
    return episodes, family


def read_kick_shares(path: Path) -> dict[str, float]:
    """Each member's largest kick kept up from rest, as a share of the physical bound."""
    with path.open(newline="") as f:
        return {r["member"]: float(r["kick_share_of_bound"]) for r in csv.DictReader(f)}


def _share(episodes: Iterable[Episode]) -> float:
    kept = [e.success for e in episodes]
    return sum(kept) / len(kept) if kept else math.nan


def _paired_ratio(member: list[Episode], reference: list[Episode], scenario: str) -> float:
    """IQM of the member's cost over the reference's, episode by episode where both stay up (and
    the reference's cost is positive, as the comparison's paired cost has it)."""
    theirs = {e.seed: e for e in reference if e.scenario == scenario and e.success and e.cost_no_x > 0.0}
    ratios = [
        e.cost_no_x / theirs[e.seed].cost_no_x
        for e in member
        if e.scenario == scenario and e.success and e.seed in theirs
    ]
    return float(iqm(np.array(ratios))) if ratios else math.nan


def _chatter(episodes: list[Episode], scenario: str) -> float:
    values = [e.chatter for e in episodes if e.scenario == scenario and e.success]
    return float(iqm(np.array(values))) if values else math.nan


def _by_scenario(episodes: list[Episode], group: str) -> dict[str, list[Episode]]:
    out: dict[str, list[Episode]] = defaultdict(list)
    for e in episodes:
        if e.group == group:
            out[e.scenario].append(e)
    return out


def checks(
    label: str, runs: dict[str, list[Episode]], kick_share: dict[str, float], residual: bool
) -> dict[str, Check]:
    """The targets' figures for the learned member ``label``."""
    mine = runs[label]
    lqr = runs[REFERENCE_FAMILY]
    out: dict[str, Check] = {}
    share = kick_share.get(label, math.nan)
    out["kick"] = Check(f"{share:.0%}", share >= KICK_SHARE) if math.isfinite(share) else Check("–", None)
    # Plant error where some linear reference keeps every episode up, and every COM bias.
    kept_by_some = {
        scenario
        for ref in LINEAR
        if ref in runs
        for scenario, eps in _by_scenario(runs[ref], "plant error").items()
        if all(e.success for e in eps)
    }
    demanded = [e for e in mine if (e.group == "plant error" and e.scenario in kept_by_some) or e.group == "COM bias"]
    up = _share(demanded)
    out["plant, COM"] = Check(f"{up:.0%}", up == 1.0) if demanded else Check("–", None)
    noise = _share(e for e in mine if e.scenario in NOISE_SCENARIOS)
    out["noise"] = Check(f"{noise:.0%}", noise >= NOISE_SHARE) if math.isfinite(noise) else Check("–", None)
    ratio = _paired_ratio(mine, lqr, "nominal")
    out["nominal cost"] = Check(f"{ratio:.2f}×", ratio <= 1.0) if math.isfinite(ratio) else Check("–", None)
    chatter = _chatter(mine, "nominal") / _chatter(lqr, "nominal")
    out["chatter"] = Check(f"{chatter:.2f}×", chatter <= CHATTER_FACTOR) if math.isfinite(chatter) else Check("–", None)
    if residual:
        tuned = runs[TUNED]
        groups = sorted({e.group for e in tuned})
        below = [
            g for g in groups if _share(e for e in mine if e.group == g) < _share(e for e in tuned if e.group == g)
        ]
        out["≥ tuned"] = Check(f"below in {len(below)} of {len(groups)} groups", not below)
        ratio = _paired_ratio(mine, tuned, "nominal")
        out["cheaper than tuned"] = Check(f"{ratio:.2f}×", ratio < 1.0) if math.isfinite(ratio) else Check("–", None)

        def back(episodes: list[Episode]) -> float:
            kept = [e.x_returned for e in episodes if e.scenario == X_RETURN_SCENARIO and e.success]
            return sum(kept) / len(kept) if kept else math.nan

        mine_back, tuned_back = back(mine), back(tuned)
        out["x back"] = (
            Check(f"{mine_back:.0%} (tuned {tuned_back:.0%})", mine_back > tuned_back)
            if math.isfinite(mine_back)
            else Check("–", None)
        )
    return out


def table(results: Path) -> str:
    """The markdown table of every learned member of the run in ``results``, then of every family."""
    runs, family = read_runs(results / "runs.csv")
    kick_share = read_kick_shares(results / "robustness.csv")
    residual_families = {f for f in family.values() if f" + {TUNED}" in f}
    columns = (*TARGETS, *RESIDUAL_TARGETS) if residual_families else TARGETS
    lines = ["| member | " + " | ".join(columns) + " |", "|---|" + "---|" * len(columns)]
    verdicts: dict[str, list[dict[str, Check]]] = defaultdict(list)
    for label in sorted(family, key=lambda m: (family[m], m)):
        found = checks(label, runs, kick_share, family[label] in residual_families)
        verdicts[family[label]].append(found)
        lines.append(f"| {label} | " + " | ".join(found[c].cell() if c in found else "" for c in columns) + " |")
    lines += ["", "| family | seeds | " + " | ".join(columns) + " |", "|---|---|" + "---|" * len(columns)]
    for name, members in verdicts.items():
        cells = []
        for c in columns:
            met = [m[c].met for m in members if c in m]
            cells.append("" if not met else "✓" if all(met) else f"✗ ({sum(1 for v in met if v)} of {len(met)})")
        lines.append(f"| {name} | {len(members)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    """The run's folder; one without the run's CSVs is refused (one line, exit 2)."""
    p = ArgumentParser(
        prog="python baselines/targets.py",
        description="Which learned balancers meet the targets, seed by seed, on the benchmark's last run.",
    )
    p.add_argument(
        "--results",
        type=Path,
        default=HERE / "results",
        help="a folder written by baselines/compare.py [default: baselines/results]",
    )
    args = p.parse_args(argv)
    for name in ("runs.csv", "robustness.csv"):
        if not (args.results / name).is_file():
            p.error(f"--results: {args.results} has no {name}: not a folder written by baselines/compare.py")
    return args


def main(argv: Sequence[str]) -> int:
    args = parse_args(argv)
    try:
        print(table(args.results))
    except (KeyError, ValueError) as exc:
        print(
            f"python baselines/targets.py: --results: {args.results} is not a full comparison run: {exc}",
            file=sys.stderr,
        )
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
