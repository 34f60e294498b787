"""Shared pieces of ``krang-env reproduce``: the run context, the report sections and the
response metrics (the figures are :mod:`~krang_env.studies.reproduce.figures`).

Conventions: states are ``[phi, phidot, x, xdot]`` in SI units; angles are turned into degrees
only in figures and prose, as in the report.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Sequence
from typing import Any, Optional

import numpy as np

import krang_env as ke
from krang_env._core import rollout
from krang_env.envs.task import make_task_config

DEG = 180.0 / math.pi
RAD = math.pi / 180.0

#: The LQR gain the report prints in section 4.2 (Q = I, R = 1), and its x-gain-free version.
REPORT_LQR_GAIN = np.array([-225.8715, -70.5301, -1.0000, -7.8310])
REPORT_GAIN_NO_X = np.array([-225.8715, -70.5301, 0.0, -7.8310])

#: Figure resolution; with the figure sizes below each PNG stays around 100 kB.
DPI = 96

#: Kick used throughout section 4: the force lasts 0.1 s from t = 0.
KICK_DURATION = 0.1


def fmt(value: float, digits: int = 3) -> str:
    """A number with ``digits`` significant figures, without a trailing exponent for ordinary
    magnitudes."""
    if value is None or not np.isfinite(value):
        return str(value)
    if value == 0:
        return "0"
    if abs(value) < 1e-3:
        return f"{value:.1e}"
    magnitude = math.floor(math.log10(abs(value)))
    decimals = max(digits - 1 - magnitude, 0)
    return f"{value:.{decimals}f}"


# --------------------------------------------------------------------------------------------
# Report structure
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass
class Section:
    """One study's part of report.md."""

    key: str
    title: str
    setup: str = ""
    report_says: list[str] = dataclasses.field(default_factory=list)
    ours: list[str] = dataclasses.field(default_factory=list)
    notes: list[str] = dataclasses.field(default_factory=list)
    figures: list[tuple[str, str]] = dataclasses.field(default_factory=list)
    tables: list[str] = dataclasses.field(default_factory=list)
    subsections: list[Section] = dataclasses.field(default_factory=list)
    seconds: float = 0.0

    def markdown(self, level: int = 2) -> str:
        hashes = "#" * level
        out = [f"{hashes} {self.key} {self.title}", ""]
        if self.setup:
            out += [f"**Setup.** {self.setup}", ""]
        for name, caption in self.figures:
            out += [f"![{caption}]({name})", "", f"*{caption}*", ""]
        if self.report_says:
            out += ["**The report says:**", ""] + [f"- {s}" for s in self.report_says] + [""]
        if self.ours:
            out += ["**We measure:**", ""] + [f"- {s}" for s in self.ours] + [""]
        for table in self.tables:
            out += [table, ""]
        if self.notes:
            out += ["**Where and why we differ / notes:**", ""] + [f"- {s}" for s in self.notes] + [""]
        for sub in self.subsections:
            out.append(sub.markdown(level + 1))
        return "\n".join(out)


def md_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub-flavoured markdown table; floats are formatted with :func:`fmt`."""

    def cell(v: Any) -> str:
        if isinstance(v, (float, np.floating)):
            return fmt(float(v), 4)
        return str(v).replace("|", "\\|")

    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(" ---: " for _ in header) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Run context
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass
class Context:
    """What every study needs: where to write, how thorough to be, the nominal plant and its
    LQR gains."""

    out: str
    quick: bool = False
    threads: int = 2

    def __post_init__(self) -> None:
        self.params = ke.KrangParams()
        self.A, self.B = ke.linearize(self.params)
        K, _, self.lqr_poles = ke.lqr(self.A, self.B, np.eye(4), 1.0)
        #: Q = I, R = 1 LQR gain (with position feedback).
        self.K = np.asarray(K, dtype=float).ravel()
        #: The same with the x gain set to 0 (section 4.2: no position control).
        self.K0 = self.K.copy()
        self.K0[2] = 0.0
        os.makedirs(self.out, exist_ok=True)
        #: One-line key results, collected by the studies for the top of report.md.
        self.key_numbers: list[str] = []
        # What one study leaves for later ones, set by that study (absent before it runs): the
        # alternative LQR weightings, the model-error sweeps, the unlimited kicks' metrics.
        self.gain_alternatives: dict[str, Any]
        self.model_error: dict[str, dict[str, Any]]
        self.impulse_metrics: list[dict[str, Any]]

    def key(self, line: str) -> None:
        self.key_numbers.append(line)

    def path(self, name: str) -> str:
        return os.path.join(self.out, name)

    def config(
        self,
        *,
        max_current: Optional[float] = 50.0,
        control_period: float = 0.002,
        noise_deg: float = 0.0,
        phi_bias: float = 0.0,
        phi_limit: float = 1.5,
    ):
        """A rollout config without random kicks; ``phi_limit`` 1.5 rad so that blow-ups show."""
        return make_task_config(
            kick_probability=0.0,
            control_period=control_period,
            max_current=max_current,
            noise_std=(noise_deg * RAD, 0.0, 0.0, 0.0),
            phi_bias=phi_bias,
            phi_limit=phi_limit,
            initial_state_range=(0.0, 0.0, 0.0, 0.0),
        )

    def rollout(self, gains, initial_states, duration: float, config, *, record_every: int = 1, **kw):
        """:func:`krang_env._core.rollout` over ``duration`` seconds (rounded to whole records)."""
        steps = int(round(duration / config.control_period))
        steps = max(record_every, steps - steps % record_every)
        return rollout(
            np.asarray(gains, dtype=float),
            np.asarray(initial_states, dtype=float),
            steps,
            config,
            record_every=record_every,
            num_threads=self.threads,
            **kw,
        )


# --------------------------------------------------------------------------------------------
# Metrics
# --------------------------------------------------------------------------------------------


def settled(ts: float, t_end: float) -> str:
    """A settling time (:func:`krang_env.control.settling.settling_time`) as prose: '12.3 s' or
    '> 30 s (not settled)'."""
    if np.isnan(ts):
        return "diverged"
    if ts >= t_end - 1e-9:
        return f"> {fmt(t_end, 3)} s (not settled)"
    return f"{fmt(ts, 3)} s"


def peak(v: np.ndarray) -> float:
    """The signed value of largest magnitude."""
    v = np.asarray(v)
    return float(v[np.argmax(np.abs(v))])


def fit_slope(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares slope of ``y = a x`` through the origin and the R^2 of that fit."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    a = float(np.dot(x, y) / np.dot(x, x))
    ss = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum((y - a * x) ** 2)) / ss if ss > 0 else 1.0
    return a, r2


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------


class Timer:
    def __init__(self) -> None:
        self.start = time.perf_counter()

    def __call__(self) -> float:
        return time.perf_counter() - self.start
