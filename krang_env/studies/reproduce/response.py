"""Sections 4.1-4.4 of the report: the uncontrolled swing, impulse responses with and without
current saturation, and the discrete (zero-order-hold) control period."""

# Why one long file: it reproduces four sections of the report (4.1-4.4), which share their
# simulations and figures.

from __future__ import annotations

import numpy as np

import krang_env as ke
from krang_env.control.settling import settling_time
from krang_env.multisection import multisection

from .common import (
    DEG,
    KICK_DURATION,
    REPORT_GAIN_NO_X,
    REPORT_LQR_GAIN,
    Context,
    Section,
    fmt,
    md_table,
    peak,
    settled,
)
from .figures import Trace, snapshot_strip, state_figure, sweep_colors, traces_from_simulation

FORCES = (500.0, 2000.0, 3000.0, 9000.0)
PERIODS_MS = (2, 10, 50, 100, 200, 300, 500)


def _pole(p: complex) -> str:
    """A closed-loop pole as text: its real part, and its imaginary part when it has one."""
    return fmt(p.real, 4) + (f"{p.imag:+.4f}j" if abs(p.imag) > 0 else "")


def _first_crossing(t: np.ndarray, v: np.ndarray, level: float) -> float:
    idx = np.nonzero(v >= level)[0]
    return float(t[idx[0]]) if len(idx) else float("nan")


def study_4_1(ctx: Context) -> Section:
    duration = 19.0
    sim = ke.simulate([0.0, 0.1, 0.0, 0.0], duration, gains=None, max_current=None)
    t, s = np.asarray(sim.t), np.asarray(sim.states)
    phi_deg = s[:, 0] * DEG
    fig1 = state_figure(
        [traces_from_simulation(sim, color="C0")],
        "4.1 Uncontrolled system, x0 = [0, 0.1 rad/s, 0, 0] (Figure 3)",
        ctx.path("fig_4_1_uncontrolled.png"),
    )
    times = [0.0] + [_first_crossing(t, phi_deg, 45.0 * k) for k in range(1, 8)]
    times = [tk for tk in times if np.isfinite(tk)]
    fig2 = snapshot_strip(
        t,
        s,
        ctx.params,
        times,
        "4.1 Snapshots of the uncontrolled swing (dark: now, grey: previous 0.4 s;"
        " body drawn 3 l long as in the listing)",
        ctx.path("fig_4_1_snapshots.png"),
    )
    # Turning points of the swing: phidot changes sign.
    sign = np.sign(s[:, 1])
    turns = np.nonzero(sign[1:] * sign[:-1] < 0)[0] + 1
    turn_t, turn_phi = t[turns], phi_deg[turns]
    upper = turn_phi > 180.0
    periods = np.diff(turn_t[upper]) if upper.sum() >= 2 else np.array([np.nan])
    e0 = ke.energy(s[0], ctx.params)
    e1 = ke.energy(s[-1], ctx.params)
    half = len(t) // 2
    x_first, x_second = s[:half, 2].mean(), s[half:, 2].mean()

    sec = Section("4.1", "Uncontrolled system")
    sec.setup = (
        f"`simulate(x0=[0, 0.1, 0, 0], {fmt(duration)} s, gains=None)`: u = 0, F = 0, nominal "
        "parameters of the listing, RK4 with 1 ms substeps."
    )
    sec.figures = [
        (fig1, "States of the uncontrolled system (the report's Figure 3)."),
        (fig2, "Snapshots at the times phi first passes 0, 45, ..., 315 deg (the report's Figure 4)."),
    ]
    sec.report_says = [
        "The pendulum should oscillate between the extremities shown; the wheel oscillates with it.",
        "The wheel centre drifts in the positive direction over time because energy is lost to "
        "friction, so the first half-cycle dominates the net displacement.",
    ]
    sec.ours = [
        f"The body falls from upright, swings through the bottom (phi = 180 deg) and rises almost to "
        f"upright on the other side: phi spans {fmt(phi_deg.min())} to {fmt(phi_deg.max())} deg. "
        f"The turning points near upright are at phi = "
        + ", ".join(f"{fmt(p)}" for p in turn_phi[:6])
        + " deg (t = "
        + ", ".join(f"{fmt(tt)}" for tt in turn_t[:6])
        + " s), i.e. the swing loses amplitude slowly.",
        f"Full swing period (between successive turning points on the same side): {fmt(float(np.nanmean(periods)))} s.",
        f"Energy: {fmt(e0, 5)} J at t = 0, {fmt(e1, 5)} J at t = {fmt(duration)} s "
        f"({fmt(100 * (e0 - e1) / e0, 2)} % lost to the viscous term b xdot, the only loss in the model).",
        f"The wheel oscillates with each swing (x between {fmt(s[:, 2].min())} and "
        f"{fmt(s[:, 2].max())} m) and drifts forward: mean x is {fmt(x_first)} m over the first half "
        f"and {fmt(x_second)} m over the second half; x({fmt(duration)} s) = {fmt(s[-1, 2])} m.",
    ]
    sec.notes = [
        "Qualitatively the same as the report (full swings between near-upright extremes, "
        "wheel oscillating and drifting toward +x). The report gives no numbers to compare."
    ]
    return sec


def _impulse_runs(ctx: Context, max_current, duration):
    sims = [
        ke.simulate(np.zeros(4), duration, gains=ctx.K0, max_current=max_current, impulse=(F, 0.0, KICK_DURATION))
        for F in FORCES
    ]
    rows, metrics = [], []
    for F, sim in zip(FORCES, sims):
        s, t, u = np.asarray(sim.states), np.asarray(sim.t), np.asarray(sim.currents)
        m = dict(
            F=F,
            phi=peak(s[:, 0]) * DEG,
            phidot=peak(s[:, 1]) * DEG,
            x=s[-1, 2],
            xdot=peak(s[:, 3]),
            u=peak(u),
            ts=settling_time(t, s),
            t_end=t[-1],
        )
        metrics.append(m)
        rows.append([f"{F:.0f}", m["phi"], m["phidot"], m["xdot"], m["x"], m["u"], settled(m["ts"], m["t_end"])])
    table = md_table(
        [
            "F (N)",
            "peak phi (deg)",
            "peak phidot (deg/s)",
            "peak xdot (m/s)",
            "x final (m)",
            "peak u (A)",
            "settling time (2 %)",
        ],
        rows,
    )
    return sims, metrics, table


def _impulse_figure(ctx, sims, title, name):
    colors = sweep_colors(len(FORCES), "plasma")
    traces = [traces_from_simulation(sim, label=f"{F:.0f} N", color=c) for sim, F, c in zip(sims, FORCES, colors)]
    return state_figure(traces, title, ctx.path(name), legend_title="F_impulse (0.1 s)")


def study_4_2(ctx: Context) -> Section:
    duration = 15.0 if ctx.quick else 25.0
    gain_err = float(np.max(np.abs(ctx.K - REPORT_LQR_GAIN)))
    gain_err0 = float(np.max(np.abs(ctx.K0 - REPORT_GAIN_NO_X)))
    sims, metrics, table = _impulse_runs(ctx, None, duration)
    fig1 = _impulse_figure(
        ctx,
        sims,
        "4.2 Impulse responses, K = [-225.87, -70.53, 0, -7.83], no saturation (Figure 5)",
        "fig_4_2_impulse.png",
    )
    sim9 = sims[-1]
    fig2 = snapshot_strip(
        np.asarray(sim9.t),
        np.asarray(sim9.states),
        ctx.params,
        [0.0, 0.1, 0.3, 0.6, 1.0, 2.0, 4.0, 8.0],
        "4.2 Snapshots after a 9000 N, 0.1 s kick (dark: now, grey: previous 0.4 s)",
        ctx.path("fig_4_2_snapshots.png"),
        forces=lambda tt: FORCES[-1] if tt < KICK_DURATION else 0.0,
    )
    per_n = np.array([abs(m["phi"]) / m["F"] for m in metrics])
    per_n_u = np.array([abs(m["u"]) / m["F"] for m in metrics])
    ts = np.array([m["ts"] for m in metrics])
    sec = Section("4.2", "Response of the controlled system to impulsive forces")
    sec.setup = (
        f"LQR on the linearisation with Q = I, R = 1, then the x gain set to 0. Zero initial "
        f"state, F_ext = F for 0 <= t < 0.1 s, u = -K s every 2 ms (zero-order hold), no "
        f"current limit, {fmt(duration)} s."
    )
    sec.figures = [
        (fig1, "States and current for 500/2000/3000/9000 N kicks, no saturation (the report's Figure 5)."),
        (fig2, "Snapshots of the 9000 N run (the report's Figure 6)."),
    ]
    sec.report_says = [
        "LQR gains K = [-225.8715, -70.5301, -1.0000, -7.8310]; with the x gain zeroed, "
        "K = [-225.8715, -70.5301, 0, -7.8310].",
        "The closed loop is stable; the settling time does not change with the force and is about 10 s.",
        "phi, phidot, xdot return to zero; x ends at a non-zero value in the direction of the force.",
        "Peaks grow in proportion to the force; the current reaches about 100 A at 9000 N.",
    ]
    sec.ours = [
        f"`lqr(*linearize(), I, 1)` gives K = [{', '.join(fmt(k, 7) for k in ctx.K)}]; largest "
        f"difference from the report's printed gain: {gain_err:.2e} (the report prints 4 decimals); with the "
        f"x gain zeroed, K = [{', '.join(fmt(k, 7) for k in ctx.K0)}], {gain_err0:.2e} from the report's. "
        f"Closed-loop poles: {', '.join(_pole(p) for p in ctx.lqr_poles)}.",
        f"Stable for every force. Settling time (all of phi, phidot, xdot inside 2 % of their peaks): "
        f"{fmt(ts.min(), 4)}-{fmt(ts.max(), 4)} s across the four forces, i.e. independent of F.",
        f"Peaks are proportional to F: |peak phi|/F = {fmt(per_n.min() * 1000, 4)}-{fmt(per_n.max() * 1000, 4)} "
        f"deg per kN, |peak u|/F = {fmt(per_n_u.min() * 1000, 4)}-{fmt(per_n_u.max() * 1000, 4)} A per kN.",
        f"Peak current at 9000 N: {fmt(abs(metrics[-1]['u']))} A; final displacement "
        f"{fmt(metrics[-1]['x'])} m (2000 N: {fmt(metrics[1]['x'])} m).",
    ]
    sec.tables = [table]
    sec.notes = [
        f"Settling time: ours is {fmt(ts.mean(), 3)} s with a 2 % band; the report's 'about 10 s' is an "
        f"eyeball value. With the x gain zeroed the slowest pole of the (phi, phidot, xdot) loop is "
        f"at -{fmt(_slow_pole(ctx), 3)} 1/s (time constant {fmt(1 / _slow_pole(ctx), 3)} s); it sets "
        f"the slow tail of xdot, and a 2 % band takes about 4 time constants from the peak.",
        f"Peak current at 9000 N is {fmt(abs(metrics[-1]['u']))} A here versus 'as high as 100 A' in the "
        f"report; since the system is linear in F for these kicks the ratio is fixed by the gains and the "
        f"plant. The report's figure is not available to check how it read its peak.",
    ]
    ctx.impulse_metrics = metrics
    ctx.key(
        f"4.2: LQR (Q = I, R = 1) K = [{', '.join(fmt(k, 7) for k in ctx.K)}] (the report: [-225.8715, "
        f"-70.5301, -1.0000, -7.8310]); settling {fmt(ts.min(), 3)}-{fmt(ts.max(), 3)} s for every "
        f"force (the report: about 10 s); peak current {fmt(abs(metrics[-1]['u']), 3)} A at 9000 N "
        "(the report: about 100 A)."
    )
    return sec


def _slow_pole(ctx: Context) -> float:
    keep = [0, 1, 3]
    Acl = (ctx.A - ctx.B @ ctx.K0.reshape(1, 4))[np.ix_(keep, keep)]
    return float(np.min(np.abs(np.linalg.eigvals(Acl).real)))


def study_4_3(ctx: Context) -> Section:
    duration = 15.0 if ctx.quick else 25.0
    sims, metrics, table = _impulse_runs(ctx, 50.0, duration)
    fig = _impulse_figure(ctx, sims, "4.3 Impulse responses with |u| <= 50 A (Figure 7)", "fig_4_3_saturation.png")
    ref = getattr(ctx, "impulse_metrics", None)
    if ref is None:
        _, ref, _ = _impulse_runs(ctx, None, duration)
    saturated = [m["F"] for m in metrics if abs(m["u"]) >= 50.0 - 1e-9]
    u_per_n = abs(ref[1]["u"]) / ref[1]["F"]
    # Largest kick the saturated loop survives: vectorised bisection over F.
    cfg = ctx.config(max_current=50.0)
    steps_s = 12.0 if ctx.quick else 20.0

    def survives(cand):
        flat = cand.ravel()
        res = ctx.rollout(
            ctx.K0,
            np.zeros((len(flat), 4)),
            steps_s,
            cfg,
            record_every=500,
            impulse=[(float(f), 0.0, KICK_DURATION) for f in flat],
        )
        return ~np.asarray(res.fell)

    lo, hi = multisection(survives, [0.0], [60000.0], points=15, rounds=2 if ctx.quick else 3)
    ctx.key(
        f"4.3: with |u| <= 50 A only the 9000 N kick saturates; largest survivable 0.1 s kick "
        f"{fmt(lo[0], 4)}-{fmt(hi[0], 4)} N."
    )
    sec = Section("4.3", "Effect of saturation limits on the control input")
    sec.setup = f"As 4.2 but the current is clipped to [-50, 50] A; {fmt(duration)} s."
    sec.figures = [(fig, "States and current with the 50 A limit (the report's Figure 7).")]
    sec.report_says = [
        "With |u| < 50 A the settling time grows at 9000 N and the state peaks rise above the unsaturated ones."
    ]
    m9, r9 = metrics[-1], ref[-1]
    sec.ours = [
        f"Only {', '.join(f'{f:.0f} N' for f in saturated) or 'no kick'} drives the current into the "
        f"limit (the unsaturated loop needs {fmt(u_per_n * 1000, 4)} A per kN, so saturation starts "
        f"near {fmt(50.0 / u_per_n, 3)} N); the smaller kicks are identical to 4.2.",
        f"9000 N: peak phi {fmt(m9['phi'], 4)} deg (4.2: {fmt(r9['phi'], 4)}), peak xdot "
        f"{fmt(m9['xdot'], 4)} m/s (4.2: {fmt(r9['xdot'], 4)}), x final {fmt(m9['x'], 4)} m "
        f"(4.2: {fmt(r9['x'], 4)}), settling {settled(m9['ts'], m9['t_end'])} "
        f"(4.2: {settled(r9['ts'], r9['t_end'])}).",
        f"Largest 0.1 s kick the saturated loop survives (|phi| stays below 1.5 rad for "
        f"{fmt(steps_s)} s): between {fmt(lo[0], 4)} and {fmt(hi[0], 4)} N (vectorised bisection).",
    ]
    sec.tables = [table]
    d_ts = m9["ts"] - r9["ts"]
    sec.notes = [
        (
            "Direction agrees with the report (higher peaks at 9000 N), "
            if abs(m9["phi"]) > abs(r9["phi"])
            else "Unlike the report, the 9000 N peaks do not rise, "
        )
        + f"and the size is small: the current "
        f"is clipped only for {fmt(float(np.sum(np.abs(np.asarray(sims[-1].currents)) >= 50.0 - 1e-9) * 0.002), 3)} s "
        f"and the settling time changes by {fmt(d_ts, 2)} s. The report's larger effect is consistent "
        f"with its larger unsaturated current (about 100 A at 9000 N versus our "
        f"{fmt(abs(r9['u']), 3)} A)."
    ]
    return sec


def _discrete_radius(ctx: Context, Ts: float) -> float:
    """Spectral radius of the sampled (phi, phidot, xdot) loop under u = -K0 s held over Ts (the
    x integrator, which does not feed back, is left out: it is the eigenvalue 1)."""
    keep = [0, 1, 3]
    Ad, Bd = ke.discretize(ctx.A, ctx.B, Ts)
    Ad = np.asarray(Ad)[np.ix_(keep, keep)]
    Bd = np.asarray(Bd)[keep]
    return float(np.max(np.abs(np.linalg.eigvals(Ad - Bd @ ctx.K0[keep].reshape(1, 3)))))


def _delayed_radius(ctx: Context, Ts: float) -> float:
    """As :func:`_discrete_radius` but the current applied over period k is computed from the
    sample of period k - 1 (a one-period computation delay)."""
    keep = [0, 1, 3]
    Ad, Bd = ke.discretize(ctx.A, ctx.B, Ts)
    Ad = np.asarray(Ad)[np.ix_(keep, keep)]
    Bd = np.asarray(Bd)[keep]
    k = ctx.K0[keep].reshape(1, 3)
    top = np.hstack([Ad, Bd])
    bottom = np.hstack([-k, np.zeros((1, 1))])
    return float(np.max(np.abs(np.linalg.eigvals(np.vstack([top, bottom])))))


def study_4_4(ctx: Context) -> Section:
    duration = 15.0 if ctx.quick else 30.0
    force = 2000.0
    sims = [
        ke.simulate(
            np.zeros(4),
            duration,
            gains=ctx.K0,
            max_current=50.0,
            control_period=ms / 1000.0,
            impulse=(force, 0.0, KICK_DURATION),
        )
        for ms in PERIODS_MS
    ]
    lo, hi = multisection(
        lambda c: np.vectorize(lambda T: _discrete_radius(ctx, T) < 1.0)(c), [0.002], [1.0], points=15, rounds=4
    )
    ts_crit = 0.5 * (lo[0] + hi[0])
    dlo, dhi = multisection(
        lambda c: np.vectorize(lambda T: _delayed_radius(ctx, T) < 1.0)(c), [0.002], [1.0], points=15, rounds=4
    )
    ts_delay = 0.5 * (dlo[0] + dhi[0])
    rows, blown = [], []
    for ms, sim in zip(PERIODS_MS, sims):
        s, t, u = np.asarray(sim.states), np.asarray(sim.t), np.asarray(sim.currents)
        fell = bool(np.max(np.abs(s[:, 0])) > np.pi / 2)
        if fell:
            blown.append(ms)
        rows.append(
            [
                ms,
                fmt(_discrete_radius(ctx, ms / 1000.0), 4),
                peak(s[:, 0]) * DEG,
                peak(u),
                s[-1, 2],
                "falls" if fell else settled(settling_time(t, s), t[-1]),
            ]
        )
    colors = sweep_colors(len(PERIODS_MS), "turbo")
    traces = []
    for ms, sim, c in zip(PERIODS_MS, sims, colors):
        tr = traces_from_simulation(sim, label=f"{ms} ms" + (" (falls)" if ms in blown else ""), color=c, lw=1.1)
        if ms in blown:  # draw a fallen run only until it passes 90 deg
            k = int(np.nonzero(np.abs(tr.states[:, 0]) > np.pi / 2)[0][0]) + 1
            tr = Trace(tr.t[: k + 1], tr.states[: k + 1], tr.u[:k], label=tr.label, color=c, lw=1.6, ls="--")
        traces.append(tr)
    ok_tr = [tr for ms, tr in zip(PERIODS_MS, traces) if ms not in blown]
    lims = {}
    for name, k, scale in (("phi", 0, DEG), ("phidot", 1, DEG)):
        hi_ = max(np.max(np.abs(tr.states[:, k])) for tr in ok_tr) * scale * 1.3
        lims[name] = (-hi_, hi_)
    fig = state_figure(
        traces,
        "4.4 Discrete control, 2000 N kick, |u| <= 50 A (Figure 8)",
        ctx.path("fig_4_4_discrete.png"),
        legend_title="control period T_s",
        ylims=lims,
        note="phi and phidot axes fit the recovering runs; runs marked (falls) are drawn "
        "until |phi| passes 90 deg. States are sampled once per control period.",
    )
    ok_ms = [ms for ms in PERIODS_MS if ms not in blown]
    ref = np.asarray(sims[0].states)
    dev = {
        ms: float(
            np.max(np.abs(np.asarray(s.states)[:, 0] - np.interp(np.asarray(s.t), np.asarray(sims[0].t), ref[:, 0])))
            * DEG
        )
        for ms, s in zip(PERIODS_MS, sims)
        if ms not in blown
    }
    ctx.key(
        f"4.4: sampled loop unstable above T_s = {fmt(ts_crit * 1000, 4)} ms ({fmt(ts_delay * 1000, 3)} ms "
        f"with a one-period delay); simulated falls at {', '.join(f'{m} ms' for m in blown) or 'none'} "
        "(the report: unstable beyond 200 ms)."
    )
    sec = Section("4.4", "Effect of discretisation of the control input")
    sec.setup = (
        f"K as in 4.2, 2000 N kick, |u| <= 50 A, zero-order hold with T_s = "
        f"{', '.join(str(m) for m in PERIODS_MS)} ms, {fmt(duration)} s. The instability "
        "threshold is found by bisection on the spectral radius of the exactly sampled "
        "(phi, phidot, xdot) loop (`discretize`)."
    )
    sec.figures = [(fig, "Responses for control periods 2-500 ms (the report's Figure 8).")]
    sec.report_says = [
        "Up to 50 ms the response matches the continuous one; from 50 to 200 ms overshoots "
        "and peaks grow; beyond 200 ms the system blows up."
    ]
    sec.ours = [
        f"Linear sampled loop: spectral radius crosses 1 at T_s = {fmt(ts_crit * 1000, 4)} ms "
        f"(bracket {fmt(lo[0] * 1000, 5)}-{fmt(hi[0] * 1000, 5)} ms).",
        f"Simulated (nonlinear, saturated): {', '.join(f'{m} ms' for m in blown) or 'none'} fall; "
        f"{', '.join(f'{m} ms' for m in ok_ms)} recover.",
        "Largest deviation of phi from the 2 ms run: "
        + ", ".join(f"{m} ms: {fmt(d, 3)} deg" for m, d in dev.items() if m != 2)
        + ".",
    ]
    sec.tables = [
        md_table(["T_s (ms)", "spectral radius", "peak phi (deg)", "peak u (A)", "x final (m)", "outcome"], rows)
    ]
    sec.notes = [
        f"The report puts the limit between 200 and 300 ms ('beyond 200 ms ... blows up'); we find "
        f"{fmt(ts_crit * 1000, 3)} ms, so "
        f"{'300 ms still recovers here' if 300 in ok_ms else '300 ms already fails here too'}."
        f" The report's listing does not show how it discretised u. If the current applied over a "
        f"period were computed from the previous sample (a one-period delay), the linear threshold "
        f"would drop to {fmt(ts_delay * 1000, 3)} ms.",
    ]
    return sec
