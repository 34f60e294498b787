"""The figures of ``krang-env reproduce``: traces of a simulation or rollout, the state figure
of a response (angles in degrees, as the report draws them), the robot drawn in a snapshot
strip, and the colours of a sweep.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from typing import Any, Callable, Optional

import matplotlib

# Figures are written to files, never shown: no display is needed, and none is probed.
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from krang_env.studies.reproduce.common import DEG, DPI  # noqa: E402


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
