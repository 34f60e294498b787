"""Run controllers over the same scenarios and seeds and aggregate them with intervals.

Every controller sees the same episodes: episode ``i`` of a scenario is seeded
``seed + scenario.seed + i`` (:func:`krang_env.evaluation.evaluate`), and the scenario draws
that episode's start and kick from the seed, so a learned policy and LQR meet the same starts,
kicks and noise, and every episode of a scenario is its own. A *family* is one controller
design (``"SAC"``, ``"LQR (Q = I)"``); its members are the training seeds of a learned design.

A family's result in a group is over its data of shape (members, scenarios, episodes):

* the success rate (and the success rate within the report's 7 m travel limit) is the mean
  over the (member, scenario) cells of each cell's share kept up;
* the **paired cost** compares the costs of the episodes that both the family's member and the
  reference family (:data:`REFERENCE_FAMILY`) kept up, episode by episode: the IQM over the
  cells of the mean ratio ``cost / reference cost``, with the cost's x term out
  (``Q = diag(1, 1, 0, 1)``, ``R = 1``), so that a reference run without its x loop and a
  policy with one are costed alike, and so that falling on the hard episodes never lowers a
  cost;
* the **penalised cost** counts every episode: a fall costs, for every second the episode had
  left, :data:`FALL_COST_RATE` (what 0.5 rad of tilt and 50 A of current cost for a second),
  and the IQM over the cells of the per-episode ratio to the reference's penalised cost is one
  normalised score per group (1: as the reference; lower is better);

each with a 95 % interval of the seeds-first, scenario-stratified bootstrap of
:mod:`krang_env.studies.comparison.stats` (members resampled, then each scenario's episodes), whose
extent the tables state.
"""

# Why one long file: Comparison is one object, the runs of every member on every scenario, and
# its tables and CSVs read those same run records.

from __future__ import annotations

import csv
import math
import os
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Callable, Optional, Union

import numpy as np
from numpy.typing import NDArray

from krang_env._core import DEFAULT_CONTROL_PERIOD
from krang_env.evaluation import evaluate
from krang_env.evaluation.scenarios import Scenario, get
from krang_env.outputs import atomic_file
from krang_env.studies.comparison.linearization import Linearization, linearize_policy
from krang_env.studies.comparison.robustness import (
    REALISM_SEARCHES,
    coarsest_encoder,
    largest_kick,
    largest_latency,
    largest_noise,
    largest_tilt,
    lowest_supply_voltage,
    widest_backlash,
)
from krang_env.studies.comparison.stats import Estimate, probability_of_improvement, stratified_estimate
from krang_env.studies.comparison.suite import suite as named_suite

#: Every file ``krang-env compare`` may write into its folder (tables and figures).
OUTPUT_FILES = (
    "comparison.md",
    "summary.csv",
    "runs.csv",
    "robustness.csv",
    "realism.csv",
    "linearization.csv",
    "success.png",
    "robustness.png",
    "frontier.png",
    "kicks.png",
)

__all__ = [
    "FALL_COST_RATE",
    "OUTPUT_FILES",
    "REFERENCES",
    "REFERENCE_FAMILY",
    "Comparison",
    "Controller",
    "GroupSummary",
    "Run",
    "compare",
    "learned_controllers",
    "reference_controllers",
]

#: The family that paired and penalised costs are relative to.
REFERENCE_FAMILY = "LQR (Q = I)"

#: What a fall costs per second of the episode it cut short: 0.5 rad (the fall threshold) and
#: 50 A (the current limit) held for a second under Q = I, R = 1, i.e. 0.25 + 2500. Far above
#: what any controller pays while balancing (a 9 kN kick costs LQR a few hundred per second at
#: its worst), so that no fall can pay.
FALL_COST_RATE = 0.5**2 + 50.0**2


@dataclass(frozen=True)
class Controller:
    """A policy in the comparison.

    Attributes:
        family: the design it belongs to, the row label of the tables.
        label: this member, e.g. ``"SAC s1"`` (the family for a single member).
        policy: anything with SB3's batched ``predict``.
        seed: its training seed, or ``None`` for a designed controller.
        searches: the robustness searches it may run (``"kick"``, ``"tilt"``, ``"noise"``, and
            those of a robot as built, :data:`~krang_env.studies.comparison.robustness.REALISM_SEARCHES`);
            a figure not searched is NaN and shows as "–".
    """

    family: str
    label: str
    policy: Any
    seed: Optional[int] = None
    searches: tuple[str, ...] = ("kick", "tilt", "noise", *REALISM_SEARCHES)


@dataclass(frozen=True)
class Run:
    """One episode of one controller (the metrics are those of
    :class:`krang_env.evaluation.EpisodeResult`)."""

    family: str
    label: str
    training_seed: Optional[int]
    group: str
    scenario: str
    episode_seed: int
    success: bool
    cost: float
    time_alive: float
    duration: float = math.nan
    cost_no_x: float = math.nan
    current_squared: float = math.nan
    chatter: float = math.nan
    max_abs_x: float = math.nan
    x_return_time: float = math.nan
    success_within_travel: bool = False

    @property
    def penalised_cost(self) -> float:
        """:attr:`cost_no_x`, plus :data:`FALL_COST_RATE` for each second a fall cut off."""
        return self.cost_no_x + FALL_COST_RATE * max(self.duration - self.time_alive, 0.0) * (not self.success)


@dataclass(frozen=True)
class GroupSummary:
    """A family's figures in one group (see the module docstring)."""

    success: Estimate
    success_within_travel: Estimate
    paired_cost: Estimate
    penalised_cost: Estimate
    #: Mean |Δu| per control period, A; ∫u² dt, A² s; max |x|, m: IQMs over the cells.
    chatter: Estimate
    effort: Estimate
    max_abs_x: Estimate
    #: Share of the episodes kept up whose x is back within 0.1 m at the end.
    x_returned: Estimate
    #: rliable's probability of improvement over the reference on the penalised cost: the
    #: chance that a (member, scenario) of this family costs less than one of the reference
    #: in the same scenario (0.5: alike).
    improvement: Estimate = Estimate(math.nan, math.nan, math.nan, 0)
    #: (members, scenarios, episodes) behind the figures.
    extent: tuple[int, int, int] = (0, 0, 0)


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
    #: label -> search -> what the controller survives of a robot as built (the ``realism``
    #: suite's searches, :data:`~krang_env.studies.comparison.robustness.REALISM_SEARCHES`).
    realism: dict[str, dict[str, float]] = field(default_factory=dict)
    #: label -> the policy's linearisation at upright (as given, no scenario's overrides).
    linearizations: dict[str, Linearization] = field(default_factory=dict)
    wall_s: float = 0.0
    _summaries: dict[tuple[str, str, int], GroupSummary] = field(default_factory=dict, repr=False, compare=False)

    @property
    def families(self) -> tuple[str, ...]:
        """The families in the order their first member was given."""
        return tuple(dict.fromkeys(c.family for c in self.controllers))

    def members(self, family: str) -> tuple[Controller, ...]:
        """The controllers of ``family``."""
        return tuple(c for c in self.controllers if c.family == family)

    def _cube(self, family: str, group: str, value: Any) -> NDArray[np.float64]:
        """``value(run)`` of ``family``'s runs in ``group`` as (members, scenarios, episodes),
        scenarios and episodes in a fixed order shared by every family."""
        runs = [r for r in self.runs if r.family == family and r.group == group]
        members = list(dict.fromkeys(r.label for r in runs))
        scenarios = list(dict.fromkeys(r.scenario for r in runs))
        seeds = sorted({r.episode_seed for r in runs})
        cube = np.full((len(members), len(scenarios), len(seeds)), np.nan)
        m = {k: i for i, k in enumerate(members)}
        c = {k: i for i, k in enumerate(scenarios)}
        e = {k: i for i, k in enumerate(seeds)}
        for r in runs:
            cube[m[r.label], c[r.scenario], e[r.episode_seed]] = value(r)
        return cube

    def summary(self, family: str, group: str) -> GroupSummary:
        """``family``'s :class:`GroupSummary` in ``group`` (computed once per run count: the
        bootstraps take a fraction of a second each)."""
        key = (family, group, len(self.runs))
        cached = self._summaries.get(key)
        if cached is None:
            cached = self._summaries[key] = self._summary(family, group)
        return cached

    def _summary(self, family: str, group: str) -> GroupSummary:
        cube = lambda value: self._cube(family, group, value)  # noqa: E731
        successes = cube(lambda r: float(r.success))
        success = stratified_estimate(successes)
        travel = stratified_estimate(cube(lambda r: float(r.success_within_travel)))
        reference = self._reference_runs(group)
        if reference is None:
            paired = penalised = improvement = Estimate(math.nan, math.nan, math.nan, 0)
        else:

            def ratio(r: Run) -> float:
                ref = reference[(r.scenario, r.episode_seed)]
                both = r.success and ref.success and ref.cost_no_x > 0.0
                return r.cost_no_x / ref.cost_no_x if both else math.nan

            paired = stratified_estimate(cube(ratio), "iqm")
            penalised = stratified_estimate(
                cube(lambda r: r.penalised_cost / reference[(r.scenario, r.episode_seed)].penalised_cost), "iqm"
            )
            # Lower cost is better: the scores are the negated penalised costs.
            improvement = probability_of_improvement(
                cube(lambda r: -r.penalised_cost), self._cube(REFERENCE_FAMILY, group, lambda r: -r.penalised_cost)
            )
        kept = lambda value: cube(lambda r: value(r) if r.success else math.nan)  # noqa: E731
        return GroupSummary(
            success=success,
            success_within_travel=travel,
            paired_cost=paired,
            penalised_cost=penalised,
            chatter=stratified_estimate(kept(lambda r: r.chatter), "iqm"),
            effort=stratified_estimate(kept(lambda r: r.current_squared), "iqm"),
            max_abs_x=stratified_estimate(kept(lambda r: r.max_abs_x), "iqm"),
            x_returned=stratified_estimate(kept(lambda r: float(math.isfinite(r.x_return_time)))),
            improvement=improvement,
            extent=successes.shape,
        )

    def _reference_runs(self, group: str) -> Optional[dict[tuple[str, int], Run]]:
        runs = {(r.scenario, r.episode_seed): r for r in self.runs if r.family == REFERENCE_FAMILY and r.group == group}
        return runs or None

    def summary_rows(self) -> list[dict[str, Any]]:
        """One row per group and family: the CSV of the summary."""
        rows = []
        for group in self.groups:
            for family in self.families:
                summary = self.summary(family, group)
                row: dict[str, Any] = {"group": group, "controller": family, "members": len(self.members(family))}
                for name, est in vars(summary).items():
                    if not isinstance(est, Estimate):
                        continue
                    row[name] = est.value
                    row[f"{name}_ci_low"] = est.low
                    row[f"{name}_ci_high"] = est.high
                    row[f"{name}_runs"] = est.runs
                row["members_scenarios_episodes"] = "x".join(map(str, summary.extent))
                row["interval_over"] = summary.success.over
                rows.append(row)
        return rows

    def robustness_rows(self) -> list[dict[str, Any]]:
        """One row per controller, grouped by family (in :attr:`families` order) and then by
        training seed: its largest survivable kick, initial tilt and phi noise."""
        order = {family: i for i, family in enumerate(self.families)}
        members = sorted(self.controllers, key=lambda c: (order[c.family], -1 if c.seed is None else c.seed))
        kick_limit, tilt_limit = physical_limits()
        return [
            {
                "controller": c.family,
                "member": c.label,
                "largest_kick_N": self.robustness[c.label][0],
                "kick_bound_N": kick_limit,
                "kick_share_of_bound": self.robustness[c.label][0] / kick_limit,
                "largest_tilt_rad": self.robustness[c.label][1],
                "largest_tilt_deg": math.degrees(self.robustness[c.label][1]),
                "tilt_bound_rad": tilt_limit,
                "tilt_share_of_bound": self.robustness[c.label][1] / tilt_limit,
                "largest_noise_rad": self.robustness[c.label][2],
                "largest_noise_deg": math.degrees(self.robustness[c.label][2]),
            }
            for c in members
            if c.label in self.robustness
        ]

    def realism_rows(self) -> list[dict[str, Any]]:
        """One row per controller (in :attr:`families` order, then by training seed): the
        largest latency, lowest bus voltage, coarsest encoder and widest backlash it survives."""
        order = {family: i for i, family in enumerate(self.families)}
        members = sorted(self.controllers, key=lambda c: (order[c.family], -1 if c.seed is None else c.seed))
        rows = []
        for c in members:
            if c.label not in self.realism:
                continue
            found = self.realism[c.label]
            latency = found.get("latency", math.nan)
            rows.append(
                {
                    "controller": c.family,
                    "member": c.label,
                    "largest_latency_periods": latency,
                    "largest_latency_s": latency * DEFAULT_CONTROL_PERIOD,
                    "lowest_supply_V": found.get("voltage", math.nan),
                    "coarsest_encoder_cpr": found.get("encoder", math.nan),
                    "widest_backlash_rad": found.get("backlash", math.nan),
                    "widest_backlash_deg": math.degrees(found.get("backlash", math.nan)),
                }
            )
        return rows

    def to_markdown(self) -> str:
        """The success pivot, the per-group table with intervals, paired and penalised costs,
        the behaviour metrics, and the robustness table."""
        families = self.families
        summaries = {(g, f): self.summary(f, g) for g in self.groups for f in families}
        lines = [
            f"Suite `{self.suite}`: {self.episodes} independent episodes per scenario and member (seeds from "
            f"{self.seed}). Share of episodes kept up:",
            "",
            "| group | " + " | ".join(families) + " |",
            "|---|" + "---|" * len(families),
        ]
        for group in self.groups:
            cells = [
                f"{summaries[group, f].success.value:.0%}" if summaries[group, f].success.runs else "–"
                for f in families
            ]
            lines.append(f"| {group} | " + " | ".join(cells) + " |")
        lines += [
            "",
            "Success, success within the report's 7 m travel limit, and costs relative to "
            f"{REFERENCE_FAMILY}: *paired* over the episodes both kept up (IQM of per-episode ratios), "
            f"*penalised* over all episodes with a fall costing {FALL_COST_RATE:g} per second it cut off; "
            "P(cheaper): rliable's probability of improvement on the penalised cost; "
            "cost = sum T_s (s'Qs + R u^2), Q = diag(1, 1, 0, 1) (x out), R = 1. "
            "[95 % CI]: seeds-first, scenario-stratified bootstrap.",
            "",
            "| group | controller | members × scenarios × episodes | success | within 7 m | paired cost | "
            f"penalised cost | P(cheaper than {REFERENCE_FAMILY}) |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for group in self.groups:
            for family in families:
                g = summaries[group, family]
                lines.append(
                    f"| {group} | {family} | {' × '.join(map(str, g.extent))} | {g.success.format('.2f')} | "
                    f"{g.success_within_travel.format('.2f')} | {g.paired_cost.format('.3g')} | "
                    f"{g.penalised_cost.format('.3g')} | {g.improvement.format('.2f')} |"
                )
        lines += [
            "",
            "Behaviour over the episodes kept up (IQM [95 % CI]): chatter = mean |Δu| per control period; "
            "effort = ∫u² dt; x returned = share back within 0.1 m at the end.",
            "",
            "| group | controller | chatter (A) | effort (A² s) | max \\|x\\| (m) | x returned |",
            "|---|---|---|---|---|---|",
        ]
        for group in self.groups:
            for family in families:
                g = summaries[group, family]
                lines.append(
                    f"| {group} | {family} | {g.chatter.format('.3g')} | {g.effort.format('.3g')} | "
                    f"{g.max_abs_x.format('.3g')} | {g.x_returned.format('.2f')} |"
                )
        if self.robustness:
            kick_limit, tilt_limit = physical_limits()
            lines += [
                "",
                "What each controller survives from rest, with the 50 A limit, and as a share of the physical "
                f"limit (`krang_env.kick_bound`: {kick_limit / 1e3:.2f} kN for a 0.1 s kick at a 2 ms period; "
                f"`krang_env.tilt_bound`: {math.degrees(tilt_limit):.1f}°); a kick or tilt counts when every "
                "smaller one of both signs on the search's grid is survived too.",
                "",
                "| controller | member | largest kick (kN, 0.1 s) | share of bound | largest initial tilt (deg) "
                "| share of bound | largest phi noise (deg std) |",
                "|---|---|---|---|---|---|---|",
            ]
            for row in self.robustness_rows():
                lines.append(
                    f"| {row['controller']} | {row['member']} | {_cell(row['largest_kick_N'] / 1e3, '.2f')} "
                    f"| {_cell(row['kick_share_of_bound'], '.0%')} | {_cell(row['largest_tilt_deg'], '.1f')} "
                    f"| {_cell(row['tilt_share_of_bound'], '.0%')} | {_cell(row['largest_noise_deg'], '.1f')} |"
                )
        if self.realism:
            lines += [
                "",
                "What each controller survives of a robot as built (`krang_env.studies.comparison.robustness`): the "
                "2000 N, 0.1 s kick of both signs from rest, the 50 A limit, one gap at a time; a value counts "
                "when every milder one on the search's grid is survived too.",
                "",
                "| controller | member | largest latency (ms) | lowest bus voltage (V) "
                "| coarsest encoder (counts/rev) | widest backlash (deg) |",
                "|---|---|---|---|---|---|",
            ]
            for row in self.realism_rows():
                lines.append(
                    f"| {row['controller']} | {row['member']} | {_cell(row['largest_latency_s'] * 1e3, '.0f')} "
                    f"| {_cell(row['lowest_supply_V'], '.2f')} | {_cell(row['coarsest_encoder_cpr'], '.0f')} "
                    f"| {_cell(row['widest_backlash_deg'], '.2f')} |"
                )
        if self.linearizations:
            lines += [
                "",
                "Each policy linearised at upright as given (`krang_env.studies.comparison.linearization`): the "
                "effective "
                "gain K (u ≈ offset − K s, by central differences of `predict`) and the slowest rate of the closed "
                "loop A_d − B_d K at its decision period (negative: the loop is stable).",
                "",
                "| controller | member | K (A/rad, A s/rad, A/m, A s/m) | offset (A) | slowest rate (1/s) | stable |",
                "|---|---|---|---|---|---|",
            ]
            for row in self.linearization_rows():
                gains = ", ".join(f"{row[f'k_{n}']:.4g}" for n in ("phi", "phidot", "x", "xdot"))
                lines.append(
                    f"| {row['controller']} | {row['member']} | {gains} | {row['offset_A']:.3g} | "
                    f"{row['slowest_rate_per_s']:.3g} | {'yes' if row['stable'] else 'no'} |"
                )
        return "\n".join(lines)

    def linearization_rows(self) -> list[dict[str, Any]]:
        """One row per controller with a linearisation: its effective gain, offset, slowest
        closed-loop rate and stability."""
        rows = []
        for c in self.controllers:
            lin = self.linearizations.get(c.label)
            if lin is None:
                continue
            row: dict[str, Any] = {"controller": c.family, "member": c.label}
            row.update({f"k_{n}": float(k) for n, k in zip(("phi", "phidot", "x", "xdot"), lin.gains)})
            row.update(offset_A=lin.offset, period_s=lin.period, slowest_rate_per_s=lin.slowest_rate, stable=lin.stable)
            rows.append(row)
        return rows

    def write(self, out: Union[str, os.PathLike]) -> dict[str, str]:
        """Writes ``comparison.md``, ``summary.csv``, ``runs.csv``, ``linearization.csv`` and
        (with robustness results) ``robustness.csv`` and ``realism.csv`` into ``out``, each
        written whole or not at all; returns the paths by kind."""
        os.makedirs(out, exist_ok=True)
        paths = {
            "markdown": os.path.join(out, "comparison.md"),
            "summary": os.path.join(out, "summary.csv"),
            "runs": os.path.join(out, "runs.csv"),
            "linearization": os.path.join(out, "linearization.csv"),
        }
        with atomic_file(paths["markdown"]) as f:
            f.write(self.to_markdown() + "\n")
        _write_csv(paths["summary"], self.summary_rows())
        _write_csv(paths["runs"], [vars(r) for r in self.runs])
        _write_csv(paths["linearization"], self.linearization_rows())
        if self.robustness:
            paths["robustness"] = os.path.join(out, "robustness.csv")
            _write_csv(paths["robustness"], self.robustness_rows())
        if self.realism:
            paths["realism"] = os.path.join(out, "realism.csv")
            _write_csv(paths["realism"], self.realism_rows())
        return paths


def _cell(value: float, spec: str) -> str:
    """A table cell: ``value`` formatted, "–" where it was not searched (NaN)."""
    return "–" if math.isnan(value) else format(value, spec)


def physical_limits(kick_duration: float = 0.1) -> tuple[float, float]:
    """The null-controllable bounds that the robustness searches are measured against: the
    largest kick of ``kick_duration`` s from rest (N) and the largest tilt from rest (rad) from
    which any controller holding at most 50 A over the 2 ms period can recover the linearised
    nominal plant."""
    from krang_env._core import kick_bound, tilt_bound

    return (
        kick_bound(kick_duration, control_period=DEFAULT_CONTROL_PERIOD, max_current=50.0),
        tilt_bound(max_current=50.0),
    )


def _write_csv(path: str, rows: list[dict[str, Any]]) -> None:
    with atomic_file(path, newline="") as f:
        if not rows:
            return
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


#: The designed references by their short name (``krang-env compare --references``).
REFERENCES = ("lqr", "tuned", "lqg", "mpc")


#: The robustness searches the MPC runs by default: not the noise search, under which its limit
#: is active at nearly every step (each such step a QP solve of a few milliseconds).
MPC_SEARCHES = ("kick", "tilt")


def reference_controllers(
    decision_periods: Iterable[int] = (),
    names: Sequence[str] = REFERENCES,
    mpc_searches: Sequence[str] = MPC_SEARCHES,
) -> list[Controller]:
    """LQR (Q = I, R = 1, the report's weights, discrete design at 2 ms), the tuned linear
    reference (:func:`krang_env.control.tune.tuned_policy`, "LQR (tuned)"), LQG (the Q = I gains on
    a Kalman estimate) and MPC (:class:`~krang_env.control.policies.MPCPolicy`: the same weights with
    the 50 A limit as a hard constraint); for each ``action_repeat`` k > 1 in
    ``decision_periods``, the LQR designed for a k-times-longer period and held over it.
    ``names`` picks the references, a subset of :data:`REFERENCES` in any order (the held LQR
    designs come with ``"lqr"``); ``mpc_searches`` the robustness searches of the MPC.

    Raises:
        ValueError: a name not in :data:`REFERENCES`.
    """
    unknown = sorted(set(names) - set(REFERENCES))
    if unknown:
        raise ValueError(f"references must be among {', '.join(REFERENCES)}, got {', '.join(unknown)}")
    from krang_env.control.policies import LQGPolicy, LQRPolicy, MPCPolicy
    from krang_env.control.tune import tuned_policy
    from krang_env.learned import HeldPolicy

    out = []
    if "lqr" in names:
        out.append(Controller("LQR (Q = I)", "LQR (Q = I)", LQRPolicy()))
    if "tuned" in names:
        out.append(Controller("LQR (tuned)", "LQR (tuned)", tuned_policy()))
    if "lqg" in names:
        out.append(Controller("LQG", "LQG", LQGPolicy()))
    if "mpc" in names:
        out.append(Controller("MPC", "MPC", MPCPolicy(), searches=tuple(mpc_searches)))
    for k in sorted(set(decision_periods) - {1} if "lqr" in names else ()):
        family = f"LQR (Q = I, {k * DEFAULT_CONTROL_PERIOD * 1e3:g} ms)"
        policy = HeldPolicy(LQRPolicy(control_period=k * DEFAULT_CONTROL_PERIOD), k, name=family)
        out.append(Controller(family, family, policy))
    return out


def _task_of(env_id: str) -> dict[str, Any]:
    """What a registered id changes in the nominal task, beyond its decision period (which the
    family name shows already); unknown ids count as changed."""
    from krang_env.envs.registration import VARIANTS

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
    those scenarios apply them to LQR-type controllers); for the ``realism`` suite instead the
    largest latency, lowest bus voltage, coarsest encoder and widest gear backlash it survives
    (with the no-x-gain change of that suite's scenarios)."""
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
    realism_scenario = get("latency_2ms")  # the realism sweeps' overrides (no x gain)
    beyond = suite == "realism"
    for controller in controllers:
        t0 = time.perf_counter()
        try:
            result.linearizations[controller.label] = linearize_policy(controller.policy)
        except ValueError as exc:  # e.g. non-finite actions: say whose
            raise ValueError(f"{controller.label}: {exc}") from None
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
                            duration=float(scenario_result.scenario.duration),
                            cost_no_x=float(episode.cost_no_x),
                            current_squared=float(episode.current_squared),
                            chatter=float(episode.chatter),
                            max_abs_x=float(episode.max_abs_x),
                            x_return_time=float(episode.x_return_time),
                            success_within_travel=bool(episode.success_within_travel),
                        )
                    )
        if robustness and beyond:
            searched, policy = controller.searches, _with_overrides(controller.policy, realism_scenario)
            searches: dict[str, Callable[[Any], float]] = {
                "latency": largest_latency,
                "voltage": lowest_supply_voltage,
                "encoder": coarsest_encoder,
                "backlash": widest_backlash,
            }
            result.realism[controller.label] = {
                name: search(policy) if name in searched else math.nan for name, search in searches.items()
            }
        elif robustness:
            searched = controller.searches
            result.robustness[controller.label] = (
                largest_kick(_with_overrides(controller.policy, kick_scenario)) if "kick" in searched else math.nan,
                largest_tilt(_with_overrides(controller.policy, tilt_scenario)) if "tilt" in searched else math.nan,
                largest_noise(_with_overrides(controller.policy, noise_scenario)) if "noise" in searched else math.nan,
            )
        if progress:
            print(f"{controller.label}: done in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    result.wall_s = time.perf_counter() - start
    return result
