"""Beyond the report: its section 4.4 (the control period) with a one-period delay.

The report finds the sampled loop stable up to 200 ms and "blown up" beyond. Without a delay
the exactly sampled loop holds far longer (4.4 measures it); a loop whose command is computed
from the previous period's sample, as a real controller's is when reading, computing and
sending take a period, loses stability much sooner. This study runs the same 2000 N kick through
the task's own latency option (``action_delay = 1`` control period) at every period of 4.4, so
that the report's finding, the undelayed loop and the delayed one stand side by side.
"""

from __future__ import annotations

from functools import partial
from typing import Callable

import numpy as np

from krang_env.envs.task import make_task_config
from krang_env.multisection import multisection

from .common import DEG, KICK_DURATION, Context, Section, fmt, md_table, peak
from .figures import state_figure, sweep_colors, traces_from_rollout
from .response import PERIODS_MS, _delayed_radius, _discrete_radius

#: The kick of section 4.4, N.
FORCE = 2000.0


def _config(period: float, delay: float):
    """Section 4.4's loop (50 A, no random kick, ``phi_limit`` 1.5 rad so that blow-ups show)
    with the command ``delay`` periods late."""
    return make_task_config(
        kick_probability=0.0,
        control_period=period,
        max_current=50.0,
        phi_limit=1.5,
        initial_state_range=(0.0, 0.0, 0.0, 0.0),
        action_delay=delay,
    )


def study_4_4_delay(ctx: Context) -> Section:
    duration = 15.0 if ctx.quick else 30.0

    def run(period: float, delay: float):
        return ctx.rollout(
            ctx.K0, np.zeros((1, 4)), duration, _config(period, delay), impulse=(FORCE, 0.0, KICK_DURATION)
        )

    def recovers(periods, delay: float):
        return np.vectorize(lambda T: not bool(run(float(T), delay).fell[0]))(periods)

    def stable(periods, radius: Callable[[Context, float], float]):
        return np.vectorize(lambda T: radius(ctx, float(T)) < 1.0)(periods)

    rounds = 3 if ctx.quick else 4
    thresholds = {}
    for delay in (0.0, 1.0):
        lo, hi = multisection(partial(recovers, delay=delay), [0.002], [1.0], points=15, rounds=rounds)
        thresholds[delay] = (lo[0], hi[0])
    linear = {}
    for delay, radius in ((0.0, _discrete_radius), (1.0, _delayed_radius)):
        lo, hi = multisection(partial(stable, radius=radius), [0.002], [1.0], points=15, rounds=4)
        linear[delay] = 0.5 * (lo[0] + hi[0])
    runs = {(ms, d): run(ms / 1000.0, d) for ms in PERIODS_MS for d in (0.0, 1.0)}
    rows = []
    for ms in PERIODS_MS:
        plain, late = runs[ms, 0.0], runs[ms, 1.0]
        rows.append(
            [
                ms,
                fmt(_discrete_radius(ctx, ms / 1000.0), 4),
                "falls" if plain.fell[0] else "recovers",
                fmt(_delayed_radius(ctx, ms / 1000.0), 4),
                peak(np.asarray(late.states)[0, :, 0]) * DEG if not late.fell[0] else "—",
                "falls" if late.fell[0] else "recovers",
            ]
        )
    colors = sweep_colors(len(PERIODS_MS), "turbo")
    traces = []
    for ms, color in zip(PERIODS_MS, colors):
        late = runs[ms, 1.0]
        label = f"{ms} ms" + (" (falls)" if late.fell[0] else "")
        traces += traces_from_rollout(late, [label], colors=[color], lw=1.1)
    # As 4.4's figure: the phi and phidot axes fit the recovering runs, not the falls.
    kept = [np.asarray(runs[ms, 1.0].states)[0] for ms in PERIODS_MS if not runs[ms, 1.0].fell[0]]
    lims = {
        name: (-top, top)
        for name, k in (("phi", 0), ("phidot", 1))
        for top in [max(float(np.max(np.abs(s[:, k]))) for s in kept) * DEG * 1.3]
    }
    fig = state_figure(
        traces,
        "4.4 with a one-period delay, 2000 N kick, |u| <= 50 A",
        ctx.path("fig_4_4_delay.png"),
        legend_title="control period T_s",
        ylims=lims,
        note="the command of each period acts one period late (action_delay = 1); phi and phidot axes fit "
        "the recovering runs; a run that falls (|phi| > 1.5 rad) is drawn up to the fall.",
    )
    sim_plain = 0.5 * sum(thresholds[0.0])
    sim_late = 0.5 * sum(thresholds[1.0])
    ctx.key(
        f"4.4 with a one-period delay: the simulated loop recovers up to T_s = {fmt(sim_late * 1000, 3)} ms "
        f"(linear: {fmt(linear[1.0] * 1000, 3)} ms), against {fmt(sim_plain * 1000, 3)} ms without the delay "
        "(the report: unstable beyond 200 ms)."
    )
    sec = Section("4.4 (delay)", "Beyond the report: the control period with a one-period delay")
    sec.setup = (
        f"As 4.4 (K of 4.2, 2000 N kick, |u| <= 50 A, {fmt(duration)} s), with the task's latency option "
        "`action_delay = 1`: the current held over period k is the one computed from the sample of period "
        "k - 1. The largest period that still recovers is found by bisection on simulated runs (a run "
        "recovers when |phi| stays below 1.5 rad), with and without the delay, and on the spectral radius of "
        "the exactly sampled linear loop."
    )
    sec.figures = [(fig, "Responses for control periods 2-500 ms with the command one period late.")]
    sec.report_says = ["Beyond 200 ms the system blows up (section 4.4)."]
    sec.ours = [
        f"Without a delay: the simulated loop recovers up to {fmt(sim_plain * 1000, 3)} ms (bracket "
        f"{fmt(thresholds[0.0][0] * 1000, 6)}-{fmt(thresholds[0.0][1] * 1000, 6)} ms); the linear one is stable "
        f"up to {fmt(linear[0.0] * 1000, 4)} ms.",
        f"With a one-period delay: the simulated loop recovers up to {fmt(sim_late * 1000, 3)} ms (bracket "
        f"{fmt(thresholds[1.0][0] * 1000, 6)}-{fmt(thresholds[1.0][1] * 1000, 6)} ms); the linear one is stable "
        f"up to {fmt(linear[1.0] * 1000, 4)} ms.",
    ]
    sec.tables = [
        md_table(
            [
                "T_s (ms)",
                "spectral radius",
                "no delay",
                "spectral radius, delayed",
                "peak phi, delayed (deg)",
                "one-period delay",
            ],
            rows,
        )
    ]
    between = sim_late < 0.2 < sim_plain
    sec.notes = [
        (
            f"The report's 200 ms lies between the two: {fmt(sim_late * 1000, 3)} ms with a one-period delay and "
            f"{fmt(sim_plain * 1000, 3)} ms without. "
            if between
            else f"The report's 200 ms is not between the two ({fmt(sim_late * 1000, 3)} ms with a one-period "
            f"delay, {fmt(sim_plain * 1000, 3)} ms without). "
        )
        + "A delay of one period is what a loop gets when it reads, computes and sends within a period, "
        "which the report's listing does not show; the delayed loop's linear threshold "
        f"({fmt(linear[1.0] * 1000, 3)} ms) lies below the simulated one because a slightly unstable loop "
        f"under the 50 A limit can still hold {fmt(duration)} s."
    ]
    return sec
