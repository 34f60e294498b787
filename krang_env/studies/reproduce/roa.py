"""Section 4.7 of the report: the region of attraction in the initial tilt, found by vectorised
bisection over batched rollouts, and Table 1 (final displacement against the initial tilt)."""

from __future__ import annotations

import numpy as np

from krang_env.multisection import multisection

from .common import DEG, DPI, KICK_DURATION, RAD, Context, Section, fmt, md_table
from .figures import plt, state_figure, traces_from_rollout

#: The report's Table 1: phi0 (deg) -> x as t -> infinity (m).
REPORT_TABLE_1 = {
    1: 5.481,
    2: 5.631,
    3: 5.762,
    4: 5.957,
    5: 6.186,
    6: 6.289,
    7: 6.466,
    8: 6.697,
    9: 6.791,
    10: 6.972,
    11: 7.010,
    12: 7.356,
    13: 7.296,
    14: 7.975,
    15: 8.354,
    16: 8.855,
    17: 9.383,
    18: 9.955,
    19: 11.040,
    20: 12.447,
    21: 14.520,
}

#: Search range for the initial tilt, rad: a fall is |phi| > 1.5 rad, so start below it.
PHI_MAX = 1.49

#: (label, max_current, kick force or None)
SETUPS = [
    ("|u| <= 50 A, 2000 N kick", 50.0, 2000.0),
    ("no limit, 2000 N kick", None, 2000.0),
    ("|u| <= 50 A, no kick", 50.0, None),
    ("no limit, no kick", None, None),
    ("|u| <= 50 A, 3000 N kick", 50.0, 3000.0),
    ("|u| <= 50 A, 9000 N kick", 50.0, 9000.0),
]


def roa_boundaries(ctx: Context, setups, duration: float, points: int, rounds: int):
    """Largest recoverable initial tilt (rad) for each setup: all setups with the same current
    limit go into one rollout per round (one env per candidate, its kick per env)."""

    def ok(cand):
        inside = np.zeros(cand.shape, dtype=bool)
        for limit in {s[1] for s in setups}:
            rows = [i for i, s in enumerate(setups) if s[1] == limit]
            phis = cand[rows].ravel()
            x0 = np.zeros((len(phis), 4))
            x0[:, 0] = phis
            kicks = []
            for i in rows:
                F = setups[i][2]
                kicks += [None if F is None else (F, 0.0, KICK_DURATION)] * cand.shape[1]
            res = ctx.rollout(ctx.K0, x0, duration, ctx.config(max_current=limit), record_every=500, impulse=kicks)
            inside[rows] = ~np.asarray(res.fell).reshape(len(rows), cand.shape[1])
        return inside

    lo = np.zeros(len(setups))
    hi = np.full(len(setups), PHI_MAX)
    top_ok = ok(np.full((len(setups), 1), PHI_MAX))[:, 0]
    lo, hi = multisection(ok, lo, hi, points=points, rounds=rounds)
    return lo, hi, top_ok


def study_4_7(ctx: Context) -> Section:
    duration = 15.0 if ctx.quick else 30.0
    points, rounds = (7, 3) if ctx.quick else (15, 4)
    lo, hi, top_ok = roa_boundaries(ctx, SETUPS, duration, points, rounds)
    # The report's setup (our reading): |u| <= 50 A and the 2000 N kick of 4.4-4.5.
    b = 0.5 * (lo[0] + hi[0])
    below = np.floor(b * DEG * 10) / 10 * RAD
    pair = np.array([below, below + 0.1 * RAD])
    x0 = np.zeros((2, 4))
    x0[:, 0] = pair
    cfg = ctx.config(max_current=50.0)
    res12 = ctx.rollout(ctx.K0, x0, duration, cfg, record_every=5, impulse=(2000.0, 0.0, KICK_DURATION))
    fig12 = state_figure(
        traces_from_rollout(res12, [f"phi0 = {p * DEG:.1f} deg" for p in pair], colors=["C0", "C3"]),
        "4.7 Just inside and just outside the region of attraction, 2000 N kick, |u| <= 50 A (Figure 12)",
        ctx.path("fig_4_7_roa_boundary.png"),
        legend_title="initial tilt",
        note="a run that falls (|phi| > 1.5 rad) is drawn up to the fall.",
    )
    # Table 1: x at the end of a long run for phi0 = 1..21 deg.
    t_long = 30.0 if ctx.quick else 60.0
    degs = np.arange(1, 22)
    table_setups = SETUPS[:3]
    finals, fells = [], []
    for _, limit, F in table_setups:
        x0 = np.zeros((len(degs), 4))
        x0[:, 0] = degs * RAD
        r = ctx.rollout(
            ctx.K0,
            x0,
            t_long,
            ctx.config(max_current=limit),
            record_every=500,
            impulse=None if F is None else (F, 0.0, KICK_DURATION),
        )
        finals.append(np.asarray(r.states)[:, -1, 2])
        fells.append(np.asarray(r.fell))
    # Displacement just inside the boundary (the report: 32.5 m at 21.8 deg).
    edge = np.array([lo[0] - 0.1 * RAD, lo[0] - 0.01 * RAD, lo[0]])
    x0 = np.zeros((len(edge), 4))
    x0[:, 0] = edge
    redge = ctx.rollout(ctx.K0, x0, 2 * t_long, cfg, record_every=500, impulse=(2000.0, 0.0, KICK_DURATION))
    x_edge = np.asarray(redge.states)[:, -1, 2]
    # Peak current the unlimited loop needs at the saturated boundary.
    x0 = np.zeros((1, 4))
    x0[0, 0] = lo[0]
    run_free = ctx.rollout(
        ctx.K0, x0, 10.0, ctx.config(max_current=None), record_every=1, impulse=(2000.0, 0.0, KICK_DURATION)
    )
    u_free = float(np.max(np.abs(np.asarray(run_free.currents))))

    fig, ax = plt.subplots(figsize=(8, 4.6))
    report_x = np.array([REPORT_TABLE_1[int(d)] for d in degs])
    ax.plot(degs, report_x, "ko", label="the report's Table 1")
    for (label, _, _), xf, fl in zip(table_setups, finals, fells):
        ax.plot(degs[~fl], xf[~fl], ".-", label=label)
    ax.set_xlabel("initial tilt phi0 (deg)")
    ax.set_ylabel("final displacement x (m)")
    ax.grid(True, alpha=0.4)
    ax.legend(fontsize=8)
    ax.set_title(f"4.7 Table 1: x at t = {fmt(t_long)} s against phi0")
    fig.tight_layout()
    fig_t1 = "fig_4_7_table1.png"
    fig.savefig(ctx.path(fig_t1), dpi=DPI)
    plt.close(fig)

    rows = []
    for d, sv, a, bb, c, fa, fb, fc in zip(degs, report_x, *finals, *fells):
        rows.append(
            [
                d,
                sv,
                "falls" if fa else fmt(a, 4),
                "falls" if fb else fmt(bb, 4),
                "falls" if fc else fmt(c, 4),
                "" if fa else f"{100 * (a - sv) / sv:+.1f} %",
            ]
        )
    table1 = md_table(
        [
            "phi0 (deg)",
            "report x (m)",
            SETUPS[0][0],
            SETUPS[1][0],
            SETUPS[2][0],
            "ours (|u| <= 50 A, 2000 N) vs report",
        ],
        rows,
    )
    ok_rows = [r for r, f in zip(range(len(degs)), fells[0]) if not f]
    rel = np.array([(finals[0][i] - report_x[i]) / report_x[i] for i in ok_rows])
    roa_rows = []
    for (label, _, _), l_, h_, top in zip(SETUPS, lo, hi, top_ok):
        if top:
            roa_rows.append([label, f">= {fmt(PHI_MAX * DEG, 4)}", "recovers at the top of the search"])
        else:
            roa_rows.append([label, fmt(0.5 * (l_ + h_) * DEG, 5), f"{fmt(l_ * DEG, 6)}-{fmt(h_ * DEG, 6)}"])
    ctx.key(
        "4.7: region of attraction "
        + "; ".join(f"{r[0]}: {r[1]} deg" for r in roa_rows)
        + f" (the report: 21.8 deg in the text, 11.2/11.3 deg in Figure 12); Table 1 reproduced within "
        f"{fmt(100 * rel.min(), 2)} to {fmt(100 * rel.max(), 2)} % with the 50 A limit and the 2000 N kick."
    )
    sec = Section("4.7", "Region of attraction")
    sec.setup = (
        f"K as in 4.2 (x gain 0), 2 ms control. For each setup, vectorised bisection over the initial "
        f"tilt phi0 in (0, {fmt(PHI_MAX * DEG, 4)} deg): each round runs {points} candidate tilts per "
        f"setup in one Rust `rollout` batch ({rounds} rounds, bracket shrinks {points + 1}x per round); "
        f"a run counts as fallen if |phi| exceeds 1.5 rad within {fmt(duration)} s. Table 1 uses "
        f"{fmt(t_long)} s runs."
    )
    sec.figures = [
        (fig12, "Responses just inside and just outside the boundary (the report's Figure 12)."),
        (fig_t1, "Final displacement against initial tilt, with the report's Table 1."),
    ]
    sec.report_says = [
        "Text: the system recovers up to 21.8 deg and goes unstable beyond.",
        "Figure 12 caption: 11.2 deg recovers, 11.3 deg blows up.",
        "At that angle the wheel travels about 32.5 m; Table 1 lists x_inf from 5.481 m (1 deg) to 14.520 m (21 deg).",
        "It concludes the robot cannot rise unless the COM is within 8-9 deg of the vertical.",
    ]
    sec.ours = [
        "Region of attraction (largest recoverable phi0): " + "; ".join(f"{r[0]}: {r[1]} deg" for r in roa_rows) + ".",
        f"With |u| <= 50 A and the 2000 N kick at t = 0, the boundary is {fmt(b * DEG, 4)} deg; "
        f"phi0 = {pair[0] * DEG:.1f} deg {'falls' if res12.fell[0] else 'recovers'} and "
        f"{pair[1] * DEG:.1f} deg {'falls' if res12.fell[1] else 'recovers'}. Recovering from the "
        f"boundary tilt without the limit would need {fmt(u_free, 3)} A.",
        f"Displacement just inside that boundary: x = {fmt(x_edge[0], 4)} m at "
        f"{fmt(edge[0] * DEG, 5)} deg, {fmt(x_edge[1], 4)} m at {fmt(edge[1] * DEG, 5)} deg, "
        f"{fmt(x_edge[2], 4)} m at {fmt(edge[2] * DEG, 5)} deg (it grows without bound toward the edge).",
        f"Table 1 under the same setup: ours differs from the report's by {fmt(100 * rel.min(), 2)} % to "
        f"{fmt(100 * rel.max(), 2)} % (median {fmt(100 * float(np.median(rel)), 2)} %) over "
        f"{len(ok_rows)} tilts. Without the kick the displacement is small and linear in phi0 "
        f"({fmt(finals[2][0], 3)} m at 1 deg, {fmt(finals[2][-1], 3)} m at 21 deg).",
    ]
    sec.tables = [
        "Region of attraction in phi0 (deg):",
        md_table(["setup", "boundary (deg)", "final bracket (deg)"], roa_rows),
        "Table 1 (x at the end of the run; the report's values quoted):",
        table1,
    ]
    sec.notes = [
        "Which setup gives the report's numbers: Table 1 starts at 5.48 m for a 1 deg tilt, which a "
        "pure tilt cannot produce (ours: " + fmt(finals[2][0], 3) + " m). Adding the 2000 N, 0.1 s kick "
        "of 4.4-4.5 at t = 0 gives the Table-1 values within the percentages above, and with the "
        f"50 A limit the region of attraction becomes {fmt(b * DEG, 4)} deg"
        + (
            ", matching the report's 21.8 deg text. So the report's 4.7 runs were (by this evidence) the "
            "saturated loop with the 2000 N kick still in place."
            if abs(b * DEG - 21.8) < 0.1
            else f", {fmt(b * DEG - 21.8, 2)} deg from the report's 21.8 deg."
        ),
        f"The 11.2/11.3 deg of Figure 12 is not reproduced by that setup. Of the setups tried, the "
        f"closest is the 9000 N kick with |u| <= 50 A ({fmt(0.5 * (lo[5] + hi[5]) * DEG, 4)} deg); "
        f"the report does not say what produced its figure.",
        "Without a current limit the boundary moves out to "
        + " / ".join(f"{r[1]} deg ({r[0]})" for r in roa_rows if r[0].startswith("no limit"))
        + f", i.e. near the 1.5 rad fall threshold, at the price of currents far beyond 50 A "
        f"({fmt(u_free, 3)} A at the saturated boundary): the region of attraction is set by saturation.",
        f"The report's 32.5 m at 21.8 deg is a point on the steep edge: our displacement goes from "
        f"{fmt(x_edge[0], 3)} to {fmt(x_edge[2], 3)} m within the last 0.1 deg, so any value of that "
        "order is consistent with a boundary at 21.8 deg.",
    ]
    return sec
