"""Run controllers over the same scenarios and seeds and aggregate them with intervals.

Every controller sees the same episodes: episode ``i`` of a scenario is seeded
``seed + scenario.seed + i`` (:func:`krang_env.evaluation.evaluate`), so a learned policy and
LQR meet the same starts, kicks and noise. A *family* is one controller design (``"SAC"``,
``"LQR (Q = I)"``); its members are the training seeds of a learned design. A family's result
in a group pools its members' episodes over the group's scenarios: the success rate is their
mean, the cost the interquartile mean over the episodes that stayed up (a fallen episode's
cost stops at the fall, so it would flatter a controller that falls), each with a 95 %
percentile bootstrap interval (:mod:`krang_env.comparison.stats`).
"""

from __future__ import annotations

import csv
import math
import os
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Optional, Union

from krang_env.comparison.robustness import largest_kick, largest_noise, largest_tilt
from krang_env.comparison.stats import Estimate, estimate
from krang_env.comparison.suite import suite as named_suite
from krang_env.evaluation import evaluate
from krang_env.outputs import atomic_file
from krang_env.scenarios import Scenario, get

#: Every file ``krang-env compare`` may write into its folder (tables and figures).
OUTPUT_FILES = (
    "comparison.md",
    "summary.csv",
    "runs.csv",
    "robustness.csv",
    "success.png",
    "robustness.png",
    "frontier.png",
    "kicks.png",
)

__all__ = ["OUTPUT_FILES", "Comparison", "Controller", "Run", "compare", "learned_controllers", "reference_controllers"]


@dataclass(frozen=True)
class Controller:
    """A policy in the comparison.

    Attributes:
        family: the design it belongs to, the row label of the tables.
        label: this member, e.g. ``"SAC s1"`` (the family for a single member).
        policy: anything with SB3's batched ``predict``.
        seed: its training seed, or ``None`` for a designed controller.
    """

    family: str
    label: str
    policy: Any
    seed: Optional[int] = None


@dataclass(frozen=True)
class Run:
    """One episode of one controller."""

    family: str
    label: str
    training_seed: Optional[int]
    group: str
    scenario: str
    episode_seed: int
    success: bool
    cost: float
    time_alive: float


@dataclass
class Comparison:
    """Every run and robustness figure of a comparison (see the module docstring)."""

    suite: str
    episodes: int
    seed: int
    controllers: tuple[Controller, ...]
    groups: tuple[str, ...]
    runs: list[Run] = field(default_factory=list)
    #: label -> (largest kick N, largest tilt rad, largest phi noise std rad), with the 50 A
    #: limit, from rest.
    robustness: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    wall_s: float = 0.0

    @property
    def families(self) -> tuple[str, ...]:
        """The families in the order their first member was given."""
        return tuple(dict.fromkeys(c.family for c in self.controllers))

    def members(self, family: str) -> tuple[Controller, ...]:
        """The controllers of ``family``."""
        return tuple(c for c in self.controllers if c.family == family)

    def summary(self, family: str, group: str) -> tuple[Estimate, Estimate]:
        """``(success rate, cost IQM over the successful runs)`` of ``family`` in ``group``."""
        runs = [r for r in self.runs if r.family == family and r.group == group]
        success = estimate([r.success for r in runs], "mean")
        cost = estimate([r.cost for r in runs if r.success], "iqm")
        return success, cost

    def summary_rows(self) -> list[dict[str, Any]]:
        """One row per group and family: the CSV of the summary."""
        rows = []
        for group in self.groups:
            for family in self.families:
                success, cost = self.summary(family, group)
                rows.append(
                    {
                        "group": group,
                        "controller": family,
                        "members": len(self.members(family)),
                        "runs": success.runs,
                        "success_rate": success.value,
                        "success_ci_low": success.low,
                        "success_ci_high": success.high,
                        "cost_iqm": cost.value,
                        "cost_ci_low": cost.low,
                        "cost_ci_high": cost.high,
                        "cost_runs": cost.runs,
                    }
                )
        return rows

    def robustness_rows(self) -> list[dict[str, Any]]:
        """One row per controller, grouped by family (in :attr:`families` order) and then by
        training seed: its largest survivable kick, initial tilt and phi noise."""
        order = {family: i for i, family in enumerate(self.families)}
        members = sorted(self.controllers, key=lambda c: (order[c.family], -1 if c.seed is None else c.seed))
        return [
            {
                "controller": c.family,
                "member": c.label,
                "largest_kick_N": self.robustness[c.label][0],
                "largest_tilt_rad": self.robustness[c.label][1],
                "largest_tilt_deg": math.degrees(self.robustness[c.label][1]),
                "largest_noise_rad": self.robustness[c.label][2],
                "largest_noise_deg": math.degrees(self.robustness[c.label][2]),
            }
            for c in members
            if c.label in self.robustness
        ]

    def to_markdown(self) -> str:
        """The success pivot, the per-group table with intervals, and the robustness table."""
        families = self.families
        lines = [
            f"Suite `{self.suite}`: {self.episodes} episodes per scenario and member (seeds from {self.seed}); "
            "success rate [95 % bootstrap CI]; cost = IQM over the episodes that stayed up of "
            "sum T_s (s'Qs + R u^2), Q = I, R = 1.",
            "",
            "| group | " + " | ".join(families) + " |",
            "|---|" + "---|" * len(families),
        ]
        for group in self.groups:
            cells = [
                f"{self.summary(f, group)[0].value:.0%}" if self.summary(f, group)[0].runs else "–" for f in families
            ]
            lines.append(f"| {group} | " + " | ".join(cells) + " |")
        lines += ["", "| group | controller | runs | success [95 % CI] | cost IQM [95 % CI] |", "|---|---|---|---|---|"]
        for row in self.summary_rows():
            success = Estimate(row["success_rate"], row["success_ci_low"], row["success_ci_high"], row["runs"])
            cost = Estimate(row["cost_iqm"], row["cost_ci_low"], row["cost_ci_high"], row["cost_runs"])
            lines.append(
                f"| {row['group']} | {row['controller']} | {row['runs']} | {success.format('.2f')} "
                f"| {cost.format('.3g')} |"
            )
        if self.robustness:
            lines += [
                "",
                "| controller | member | largest kick from rest (kN, 0.1 s, 50 A) | largest initial tilt (deg) "
                "| largest phi noise (deg std) |",
                "|---|---|---|---|---|",
            ]
            for row in self.robustness_rows():
                lines.append(
                    f"| {row['controller']} | {row['member']} | {row['largest_kick_N'] / 1e3:.2f} "
                    f"| {row['largest_tilt_deg']:.1f} | {row['largest_noise_deg']:.1f} |"
                )
        return "\n".join(lines)

    def write(self, out: Union[str, os.PathLike]) -> dict[str, str]:
        """Writes ``comparison.md``, ``summary.csv``, ``runs.csv`` and (with robustness
        results) ``robustness.csv`` into ``out``, each written whole or not at all; returns
        the paths by kind."""
        os.makedirs(out, exist_ok=True)
        paths = {
            "markdown": os.path.join(out, "comparison.md"),
            "summary": os.path.join(out, "summary.csv"),
            "runs": os.path.join(out, "runs.csv"),
        }
        with atomic_file(paths["markdown"]) as f:
            f.write(self.to_markdown() + "\n")
        _write_csv(paths["summary"], self.summary_rows())
        _write_csv(paths["runs"], [vars(r) for r in self.runs])
        if self.robustness:
            paths["robustness"] = os.path.join(out, "robustness.csv")
            _write_csv(paths["robustness"], self.robustness_rows())
        return paths


def _write_csv(path: str, rows: list[dict[str, Any]]) -> None:
    with atomic_file(path, newline="") as f:
        if not rows:
            return
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def reference_controllers(decision_periods: Iterable[int] = ()) -> list[Controller]:
    """LQR (Q = I, R = 1, the report's weights, discrete design at 2 ms), the tuned linear
    reference (:func:`krang_env.tune.tuned_policy`, "LQR (tuned)") and LQG (the Q = I gains on
    a Kalman estimate); for each ``action_repeat`` k > 1 in ``decision_periods``, the
    LQR designed for a k-times-longer period and held over it."""
    from krang_env._core import DEFAULT_CONTROL_PERIOD
    from krang_env.learned import HeldPolicy
    from krang_env.policies import LQGPolicy, LQRPolicy
    from krang_env.tune import tuned_policy

    out = [
        Controller("LQR (Q = I)", "LQR (Q = I)", LQRPolicy()),
        Controller("LQR (tuned)", "LQR (tuned)", tuned_policy()),
        Controller("LQG", "LQG", LQGPolicy()),
    ]
    for k in sorted(set(decision_periods) - {1}):
        family = f"LQR (Q = I, {k * DEFAULT_CONTROL_PERIOD * 1e3:g} ms)"
        policy = HeldPolicy(LQRPolicy(control_period=k * DEFAULT_CONTROL_PERIOD), k, name=family)
        out.append(Controller(family, family, policy))
    return out


def _task_of(env_id: str) -> dict[str, Any]:
    """What a registered id changes in the nominal task, beyond its decision period (which the
    family name shows already); unknown ids count as changed."""
    from krang_env.registration import VARIANTS

    if env_id not in VARIANTS:
        return {"env_id": env_id}
    return {k: v for k, v in VARIANTS[env_id][0].items() if k != "action_repeat"}


def learned_controllers(models: Sequence[Union[str, os.PathLike]]) -> list[Controller]:
    """Loads each model (shipped name or folder) as a member of its family: the algorithm,
    with the decision period when it is not the control period and the env id when its task
    is not the nominal one."""
    from krang_env.learned import load

    out = []
    for model in models:
        policy = load(model)
        s = policy.settings
        family = s.family
        if s.action_repeat > 1:
            family += f" ({s.decision_period * 1e3:g} ms)"
        if _task_of(s.env_id):
            family += f" [{s.env_id}]"
        seed = s.training.get("seed")
        label = f"{family} s{seed}" if seed is not None else f"{family} ({os.fspath(model)})"
        out.append(Controller(family, label, policy, seed))
    return out


def _with_overrides(policy: Any, scenario: Scenario) -> Any:
    with_overrides = getattr(policy, "with_overrides", None)
    if scenario.policy_overrides and callable(with_overrides):
        return with_overrides(**scenario.policy_overrides)
    return policy


def compare(
    controllers: Sequence[Controller],
    suite: Union[str, Mapping[str, Sequence[str]]] = "quick",
    episodes: int = 20,
    seed: int = 0,
    robustness: bool = True,
    progress: bool = False,
) -> Comparison:
    """Runs every controller over the suite's scenarios (``episodes`` each, the same seeds for
    all) and, with ``robustness``, finds each one's largest survivable kick, initial tilt and
    phi noise (with the policy changes of the report's section 4.3, 4.7 and 4.9 scenarios, as
    those scenarios apply them to LQR-type controllers)."""
    if not controllers:
        raise ValueError("controllers is empty")
    labels = [c.label for c in controllers]
    if len(set(labels)) != len(labels):
        raise ValueError(f"controller labels must be unique, got {labels}")
    groups = named_suite(suite)
    start = time.perf_counter()
    label = suite if isinstance(suite, str) else "custom"
    result = Comparison(suite=label, episodes=episodes, seed=seed, controllers=tuple(controllers), groups=tuple(groups))
    kick_scenario, tilt_scenario = get("impulse_9000N_saturated"), get("tilt_20deg")
    noise_scenario = get("noise_5deg")  # its overrides (no x gain); largest_noise sets the level
    for controller in controllers:
        t0 = time.perf_counter()
        for group, scenarios in groups.items():
            try:
                evaluation = evaluate(controller.policy, list(scenarios), episodes=episodes, seed=seed)
            except ValueError as exc:  # e.g. non-finite actions: say whose
                raise ValueError(f"{controller.label}: {exc}") from None
            for scenario_result in evaluation.results:
                for episode in scenario_result.episodes:
                    result.runs.append(
                        Run(
                            family=controller.family,
                            label=controller.label,
                            training_seed=controller.seed,
                            group=group,
                            scenario=scenario_result.name,
                            episode_seed=episode.seed,
                            success=bool(episode.success),
                            cost=float(episode.cost),
                            time_alive=float(episode.time_alive),
                        )
                    )
        if robustness:
            result.robustness[controller.label] = (
                largest_kick(_with_overrides(controller.policy, kick_scenario)),
                largest_tilt(_with_overrides(controller.policy, tilt_scenario)),
                largest_noise(_with_overrides(controller.policy, noise_scenario)),
            )
        if progress:
            print(f"{controller.label}: done in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    result.wall_s = time.perf_counter() - start
    return result
