"""Shared pieces of ``krang-env reproduce``: the run context, the report sections, the response
metrics and the figure helpers.

Conventions: states are ``[phi, phidot, x, xdot]`` in SI units; angles are turned into degrees
only in figures and prose, as in the report.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Sequence
from typing import Any, Callable, Optional

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import krang_env as ke  # noqa: E402
from krang_env._core import rollout  # noqa: E402
from krang_env.envs.task import make_task_config  # noqa: E402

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


@dataclasses.dataclass
class Trace:
    """One run in a state figure: times of the states, states (R+1, 4), the currents (held from
    ``t[:len(u)]``) and how to draw it."""

    t: np.ndarray
    states: np.ndarray
    u: np.ndarray
    label: Optional[str] = None
    color: Any = None
    lw: float = 1.3
    alpha: float = 1.0
    measured_phi: Optional[np.ndarray] = None  # noisy phi the controller saw (rad), drawn faint
    ls: str = "-"


def sweep_colors(n: int, cmap: str = "viridis"):
    return [plt.get_cmap(cmap)(v) for v in np.linspace(0.0, 0.92, max(n, 1))]


#: Tilt past which a fallen rollout env is no longer drawn, rad (the studies' phi_limit is 1.5).
FALL_DRAW_LIMIT = 1.49


def traces_from_simulation(sim, **kw) -> Trace:
    return Trace(np.asarray(sim.t), np.asarray(sim.states), np.asarray(sim.currents), **kw)


def traces_from_rollout(res, labels=None, colors=None, measured: bool = False, **kw) -> list[Trace]:
    t = np.asarray(res.t)
    states = np.asarray(res.states)
    currents = np.asarray(res.currents)
    meas = np.asarray(res.measured) if measured else None
    n = states.shape[0]
    colors = colors or sweep_colors(n)
    fell = np.asarray(res.fell)
    out = []
    for i in range(n):
        s_i, u_i = states[i], currents[i]
        m_i = None if meas is None else meas[i, :, 0]
        if fell[i]:
            # A fallen env is held where it fell: draw it only up to the fall.
            over = np.nonzero(np.abs(s_i[:, 0]) > FALL_DRAW_LIMIT)[0]
            k = int(over[0]) + 1 if len(over) else len(t)
            s_i = s_i.copy()
            s_i[k:] = np.nan
            u_i = u_i.copy()
            u_i[max(k - 1, 0) :] = np.nan
            if m_i is not None:
                m_i = m_i.copy()
                m_i[max(k - 1, 0) :] = np.nan
        out.append(
            Trace(t, s_i, u_i, label=None if labels is None else labels[i], color=colors[i], measured_phi=m_i, **kw)
        )
    return out


def _fit_y(ax, series, xlim: float) -> None:
    """Y limits that fit the data shown for ``0 <= t <= xlim`` (matplotlib scales to all data)."""
    lo, hi = np.inf, -np.inf
    for t, v in series:
        shown = np.asarray(v)[np.asarray(t) <= xlim]
        shown = shown[np.isfinite(shown)]
        if len(shown):
            lo, hi = min(lo, shown.min()), max(hi, shown.max())
    if np.isfinite(lo) and np.isfinite(hi):
        pad = 0.06 * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.1
        ax.set_ylim(lo - pad, hi + pad)


def state_figure(
    traces: Sequence[Trace],
    title: str,
    path: str,
    *,
    legend_title: str = "",
    ylims: Optional[dict] = None,
    note: str = "",
    xlim: Optional[float] = None,
    legend_cols: int = 1,
) -> str:
    """The report's figure layout: phi, phidot, x, xdot in a 2 x 2 grid (angles in degrees)
    and the motor current below, spanning both columns. Returns the file name."""
    fig = plt.figure(figsize=(10.5, 7.6))
    gs = fig.add_gridspec(
        3,
        2,
        height_ratios=[1, 1, 1],
        hspace=0.45,
        wspace=0.22,
        left=0.085,
        right=0.78 if any(tr.label for tr in traces) else 0.97,
        top=0.885,
        bottom=0.07,
    )
    axes = [
        fig.add_subplot(gs[0, 0]),
        fig.add_subplot(gs[0, 1]),
        fig.add_subplot(gs[1, 0]),
        fig.add_subplot(gs[1, 1]),
        fig.add_subplot(gs[2, :]),
    ]
    names = [
        ("phi", "phi (deg)", DEG),
        ("phidot", "phidot (deg/s)", DEG),
        ("x", "x (m)", 1.0),
        ("xdot", "xdot (m/s)", 1.0),
    ]
    for tr in traces:
        if tr.measured_phi is not None:
            n = len(tr.measured_phi)
            axes[0].plot(tr.t[:n], tr.measured_phi * DEG, color="0.75", lw=0.5, zorder=0)
    for k, (name, ylabel, scale) in enumerate(names):
        ax = axes[k]
        for tr in traces:
            ax.plot(tr.t, tr.states[:, k] * scale, color=tr.color, lw=tr.lw, alpha=tr.alpha, ls=tr.ls)
        ax.set_title(name)
        ax.set_ylabel(ylabel)
        ax.set_xlabel("time (s)")
        ax.grid(True, alpha=0.4)
        if ylims and name in ylims:
            ax.set_ylim(*ylims[name])
        elif xlim:
            _fit_y(ax, [(tr.t, tr.states[:, k] * scale) for tr in traces], xlim)
        if xlim:
            ax.set_xlim(0, xlim)
    ax = axes[4]
    for tr in traces:
        n = len(tr.u)
        ax.step(tr.t[:n], tr.u, where="post", color=tr.color, lw=tr.lw, alpha=tr.alpha, label=tr.label, ls=tr.ls)
    ax.set_title("motor current u")
    ax.set_ylabel("u (A)")
    ax.set_xlabel("time (s)")
    ax.grid(True, alpha=0.4)
    if ylims and "u" in ylims:
        ax.set_ylim(*ylims["u"])
    elif xlim:
        _fit_y(ax, [(tr.t[: len(tr.u)], tr.u) for tr in traces], xlim)
    if xlim:
        ax.set_xlim(0, xlim)
    if any(tr.label for tr in traces):
        handles, labels = ax.get_legend_handles_labels()
        fig.legend(
            handles,
            labels,
            loc="center left",
            bbox_to_anchor=(0.79, 0.5),
            title=legend_title or None,
            fontsize=8.5,
            title_fontsize=9,
            ncol=legend_cols,
            frameon=False,
        )
    fig.suptitle(title, fontsize=12, y=0.99)
    if note:
        fig.text(0.5, 0.945, note, fontsize=8.5, color="0.3", va="top", ha="center")
    name = os.path.basename(path)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return name


def draw_robot(ax, state, params, *, color="k", lw=3.0, body_scale=3.0, wheel=True, alpha=1.0):
    """A stick drawing like the report's animation: the wheel (radius r, axle at height r) and
    the body as a line of ``body_scale * l`` from the axle (3 l as in the MATLAB listing)."""
    phi, x = float(state[0]), float(state[2])
    r = params.wheel_radius
    length = body_scale * params.com_height
    axle = (x, r)
    tip = (x + length * math.sin(phi), r + length * math.cos(phi))
    ax.plot([axle[0], tip[0]], [axle[1], tip[1]], "-", color=color, lw=lw, alpha=alpha, solid_capstyle="round")
    ax.plot([tip[0]], [tip[1]], "o", color=color, ms=lw * 1.6, alpha=alpha)
    if wheel:
        ax.add_patch(plt.Circle(axle, r, fill=False, color=color, lw=max(lw * 0.5, 0.8), alpha=alpha))
        spoke = -x / r
        ax.plot(
            [x, x + 0.9 * r * math.sin(spoke)],
            [r, r + 0.9 * r * math.cos(spoke)],
            "-",
            color=color,
            lw=0.8,
            alpha=alpha,
        )


def snapshot_strip(
    t: np.ndarray,
    states: np.ndarray,
    params,
    times: Sequence[float],
    title: str,
    path: str,
    *,
    trail_seconds: float = 0.4,
    trail: int = 12,
    forces: Optional[Callable[[float], float]] = None,
    cols: int = 4,
) -> str:
    """Snapshots at the given times (Figure 4/6 of the report): the darkest drawing is the state
    at that time, grey ones are the previous ``trail_seconds``. Camera centred on the wheel,
    3 m wide, as in the listing."""
    rows = int(math.ceil(len(times) / cols))
    length = 3.0 * params.com_height
    r = params.wheel_radius
    shown = [int(np.argmin(np.abs(t - tk))) for tk in times]
    lowest = min(0.0, min(r + length * math.cos(states[k, 0]) for k in shown))
    y_lo, y_hi = lowest - 0.1, length + r + 0.12
    height = 3.0 * (y_hi - y_lo) / 3.0 * 2.9 / 3.0  # axes are 3 m wide and 2.9 in wide
    fig, axes = plt.subplots(rows, cols, figsize=(2.9 * cols, (height + 0.55) * rows + 0.45), squeeze=False)
    for ax, tk in zip(axes.ravel(), times):
        k = int(np.argmin(np.abs(t - tk)))
        for j in range(trail, 0, -1):
            tj = tk - trail_seconds * j / trail
            if tj < t[0]:
                continue
            kj = int(np.argmin(np.abs(t - tj)))
            shade = 0.55 + 0.4 * (j / trail)
            draw_robot(ax, states[kj], params, color=(shade,) * 3, lw=1.2, wheel=False)
        draw_robot(ax, states[k], params, color="k", lw=3.0)
        xc = states[k, 2]
        ax.axhline(0.0, color="0.4", lw=1.0)
        ticks = np.arange(math.floor(xc - 1.5), math.ceil(xc + 1.5) + 0.01, 0.5)
        ax.plot(ticks, np.zeros_like(ticks), "|", color="0.4", ms=6)
        ax.set_xlim(xc - 1.5, xc + 1.5)
        ax.set_ylim(y_lo, y_hi)
        ax.set_aspect("equal")
        label = f"t = {t[k]:.2f} s\nphi = {states[k, 0] * DEG:.1f} deg\nx = {xc:.2f} m"
        if forces is not None and forces(t[k]) != 0:
            label += f"\nF = {forces(t[k]):.0f} N"
        ax.text(
            0.02,
            0.97,
            label,
            transform=ax.transAxes,
            va="top",
            fontsize=7.5,
            bbox=dict(facecolor="white", edgecolor="none", alpha=0.8, pad=1.0),
        )
        ax.tick_params(labelsize=7)
        ax.set_xlabel("x (m)", fontsize=7.5)
    for ax in axes.ravel()[len(times) :]:
        ax.axis("off")
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    name = os.path.basename(path)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return name


class Timer:
    def __init__(self) -> None:
        self.start = time.perf_counter()

    def __call__(self) -> float:
        return time.perf_counter() - self.start
