"""The results of :func:`krang_env.evaluation.evaluate`: one episode, one scenario, one run,
and their CSV and markdown writers (the metrics are defined in :mod:`krang_env.evaluation`)."""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass
from typing import Any, Optional, Union

import numpy as np

from krang_env.evaluation.scenarios import Scenario

__all__ = ["COLUMNS", "EpisodeResult", "EvaluationResults", "ScenarioResult"]

#: The columns of :meth:`EvaluationResults.rows` and the CSV, in order.
COLUMNS = (
    "scenario",
    "section",
    "episodes",
    "duration_s",
    "success_rate",
    "cost_mean",
    "cost_worst",
    "max_abs_phi_rad",
    "max_abs_phi_deg",
    "peak_current_A",
    "saturated_share",
    "settling_time_s",
    "final_x_m",
    "x_wander_rms_m",
    "success_within_travel_rate",
    "cost_no_x_mean",
    "current_squared_A2s",
    "chatter_A",
    "max_abs_x_m",
    "observation_filter",
    "policy_overrides",
    "wall_s",
)


@dataclass(frozen=True)
class EpisodeResult:
    """The metrics of one episode (defined in :mod:`krang_env.evaluation`)."""

    seed: int
    success: bool
    steps: int
    time_alive: float
    cost: float
    max_abs_phi: float
    peak_current: float
    saturated_steps: int
    settling_time: float
    final_x: float
    x_wander_rms: float
    #: The cost with the x term out (Q = diag(1, 1, 0, 1) of the task's weights), on the same
    #: footing for controllers with and without an x loop.
    cost_no_x: float = math.nan
    #: ∫u² dt over the episode, A² s.
    current_squared: float = math.nan
    #: Mean |u_k − u_{k−1}| over the episode's periods, A: how much the command chatters.
    chatter: float = math.nan
    #: max |x| over the episode, m.
    max_abs_x: float = math.nan
    #: The time from which |x| stays within 0.1 m to the end, s (0: it never left; ``inf``:
    #: outside at the end; ``nan``: the episode fell).
    x_return_time: float = math.nan
    #: Kept up with max |x| within the report's 7 m travel limit (section 4.7).
    success_within_travel: bool = False


@dataclass(frozen=True)
class ScenarioResult:
    """One scenario's aggregated metrics and its episodes.

    ``policy_overrides`` says what became of the scenario's overrides: ``"none"`` (the
    scenario has none), ``"applied"``, or ``"not applicable"`` (the policy has no
    ``with_overrides``). ``observation_filter`` is ``None``, ``"kalman"`` (run by the
    harness) or ``"kalman (policy's own)"`` (the policy filters itself; not filtered twice).
    """

    scenario: Scenario
    policy_overrides: str
    observation_filter: Optional[str]
    episodes: tuple[EpisodeResult, ...]
    wall_s: float

    @property
    def name(self) -> str:
        return self.scenario.name

    @property
    def success_rate(self) -> float:
        return float(np.mean([e.success for e in self.episodes]))

    @property
    def cost_mean(self) -> float:
        return float(np.mean([e.cost for e in self.episodes]))

    @property
    def cost_worst(self) -> float:
        return float(np.max([e.cost for e in self.episodes]))

    @property
    def max_abs_phi(self) -> float:
        """rad."""
        return float(np.max([e.max_abs_phi for e in self.episodes]))

    @property
    def peak_current(self) -> float:
        """A."""
        return float(np.max([e.peak_current for e in self.episodes]))

    @property
    def saturated_share(self) -> float:
        steps = sum(e.steps for e in self.episodes)
        return sum(e.saturated_steps for e in self.episodes) / steps if steps else 0.0

    @property
    def settling_time(self) -> float:
        """s; the mean over successful episodes (``inf``: one never settled; ``nan``: none
        succeeded)."""
        times = [e.settling_time for e in self.episodes if e.success]
        return float(np.mean(times)) if times else math.nan

    @property
    def final_x(self) -> float:
        """m, mean over the episodes."""
        return float(np.mean([e.final_x for e in self.episodes]))

    @property
    def x_wander_rms(self) -> float:
        """m, mean over the episodes alive in the second half (``nan`` if none)."""
        values = [e.x_wander_rms for e in self.episodes if not math.isnan(e.x_wander_rms)]
        return float(np.mean(values)) if values else math.nan

    @property
    def success_within_travel_rate(self) -> float:
        """The share of episodes kept up within the 7 m travel limit."""
        return float(np.mean([e.success_within_travel for e in self.episodes]))

    @property
    def cost_no_x_mean(self) -> float:
        return float(np.mean([e.cost_no_x for e in self.episodes]))

    @property
    def current_squared(self) -> float:
        """A² s, mean over the episodes."""
        return float(np.mean([e.current_squared for e in self.episodes]))

    @property
    def chatter(self) -> float:
        """A per period, mean over the episodes."""
        return float(np.mean([e.chatter for e in self.episodes]))

    @property
    def max_abs_x(self) -> float:
        """m, the largest over the episodes."""
        return float(np.max([e.max_abs_x for e in self.episodes]))

    def row(self) -> dict[str, Any]:
        """The scenario as one row, keyed by :data:`COLUMNS`."""
        overrides = self.policy_overrides
        if self.scenario.policy_overrides:
            overrides = f"{overrides}: " + ", ".join(
                f"{k}=" + ("(model)" if k == "model_params" else repr(v))
                for k, v in self.scenario.policy_overrides.items()
            )
        return {
            "scenario": self.scenario.name,
            "section": self.scenario.section,
            "episodes": len(self.episodes),
            "duration_s": self.scenario.duration,
            "success_rate": self.success_rate,
            "cost_mean": self.cost_mean,
            "cost_worst": self.cost_worst,
            "max_abs_phi_rad": self.max_abs_phi,
            "max_abs_phi_deg": math.degrees(self.max_abs_phi),
            "peak_current_A": self.peak_current,
            "saturated_share": self.saturated_share,
            "settling_time_s": self.settling_time,
            "final_x_m": self.final_x,
            "x_wander_rms_m": self.x_wander_rms,
            "success_within_travel_rate": self.success_within_travel_rate,
            "cost_no_x_mean": self.cost_no_x_mean,
            "current_squared_A2s": self.current_squared,
            "chatter_A": self.chatter,
            "max_abs_x_m": self.max_abs_x,
            "observation_filter": self.observation_filter or "",
            "policy_overrides": overrides,
            "wall_s": self.wall_s,
        }


def _fmt(value: float, spec: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    if isinstance(value, float) and math.isinf(value):
        return "never"
    return format(value, spec)


@dataclass(frozen=True)
class EvaluationResults:
    """The results of :func:`evaluate`: one :class:`ScenarioResult` per scenario, in order.

    Iterate over it, index it by position or scenario name, or export it with :meth:`rows`,
    :meth:`to_csv` and :meth:`to_markdown`.
    """

    policy: str
    seed: int
    episodes: int
    results: tuple[ScenarioResult, ...]
    wall_s: float

    def __iter__(self):
        return iter(self.results)

    def __len__(self) -> int:
        return len(self.results)

    def __getitem__(self, key: Union[int, str]) -> ScenarioResult:
        if isinstance(key, str):
            for result in self.results:
                if result.scenario.name == key:
                    return result
            raise KeyError(f"no result for scenario {key!r}")
        return self.results[key]

    def rows(self) -> list[dict[str, Any]]:
        """One dict per scenario, keyed by :data:`COLUMNS` (floats unrounded; ``nan`` and
        ``inf`` as defined in :mod:`krang_env.evaluation`)."""
        return [r.row() for r in self.results]

    def to_csv(self, path: Union[str, os.PathLike]) -> None:
        """Write :meth:`rows` as CSV with a header of :data:`COLUMNS` (floats in full
        precision), under a temporary name renamed into place (whole or not at all)."""
        from krang_env.outputs import atomic_file

        with atomic_file(path, newline="") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS)
            writer.writeheader()
            for row in self.rows():
                writer.writerow({k: repr(v) if isinstance(v, float) else v for k, v in row.items()})

    def to_markdown(self) -> str:
        """A markdown table, one row per scenario (max |phi| in rad and degrees; settling
        "never" for ``inf``, "—" where undefined; overrides ✗ where not applicable)."""
        header = (
            "| Scenario | Section | Success | Cost mean | Cost worst | Max \\|φ\\| rad (deg) | "
            "Peak \\|u\\| (A) | Saturated | Settling (s) | Final x (m) | x wander RMS (m) | Filter | Overrides |"
        )
        lines = [header, "|" + "---|" * 13]
        mark = {"none": "—", "applied": "applied", "not applicable": "✗ n/a"}
        for r in self.results:
            phi = r.max_abs_phi
            lines.append(
                "| "
                + " | ".join(
                    [
                        f"`{r.scenario.name}`",
                        r.scenario.section,
                        f"{r.success_rate:.2f}",
                        _fmt(r.cost_mean, ".4g"),
                        _fmt(r.cost_worst, ".4g"),
                        f"{phi:.3f} ({math.degrees(phi):.1f}°)",
                        _fmt(r.peak_current, ".1f"),
                        f"{100 * r.saturated_share:.1f} %",
                        _fmt(r.settling_time, ".2f"),
                        _fmt(r.final_x, ".3f"),
                        _fmt(r.x_wander_rms, ".3f"),
                        r.observation_filter or "—",
                        mark.get(r.policy_overrides, r.policy_overrides),
                    ]
                )
                + " |"
            )
        return "\n".join(lines)
