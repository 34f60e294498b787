"""Sections 4.9 and 4.9.1 of the report: Gaussian noise on the measured phi, and the Kalman filter
of eq. 28 that cleans it."""

from __future__ import annotations

import numpy as np

from .common import DEG, KICK_DURATION, Context, Section, fmt, md_table
from .figures import FALL_DRAW_LIMIT, Trace, state_figure


def _noise_free(ref, lw: float) -> Trace:
    """The noise-free reference run's first env, dashed black."""
    return Trace(
        np.asarray(ref.t),
        np.asarray(ref.states)[0],
        np.asarray(ref.currents)[0],
        label="no noise",
        color="k",
        lw=lw,
        ls="--",
    )


def _batch(ctx: Context, noise_deg, force, duration, seeds, *, max_current=50.0, kalman=False, seed=0, record_every=5):
    cfg = ctx.config(max_current=max_current, noise_deg=noise_deg)
    res = ctx.rollout(
        ctx.K0,
        np.zeros((seeds, 4)),
        duration,
        cfg,
        record_every=record_every,
        impulse=(force, 0.0, KICK_DURATION),
        kalman=kalman,
        seed=seed,
    )
    return res


def _stats(res, ref_x=None, control_period: float = 0.002) -> dict:
    S = np.asarray(res.states)
    U = np.asarray(res.currents)
    t = np.asarray(res.t)
    fell = np.asarray(res.fell)
    ok = ~fell
    d = dict(
        n=len(fell),
        fell=int(fell.sum()),
        fall_t=np.asarray(res.fall_step)[fell] * control_period if fell.any() else None,
    )
    if ok.any():
        tail = t > 5.0
        d["phi_std"] = float(np.std(S[ok][:, tail, 0])) * DEG
        d["phidot_std"] = float(np.std(S[ok][:, tail, 1])) * DEG
        d["xdot_std"] = float(np.std(S[ok][:, tail, 3]))
        d["u_std"] = float(np.std(U[ok][:, tail[:-1]]))
        x = S[ok][:, :, 2] - (0.0 if ref_x is None else ref_x[None, :])
        d["x_spread"] = {
            tc: float(np.std(x[:, int(np.argmin(np.abs(t - tc)))])) for tc in (15.0, 30.0, 60.0) if tc <= t[-1] + 1e-9
        }
        d["x_absmax"] = float(np.max(np.abs(S[ok][:, :, 2])))
        d["x_mean_end"] = float(np.mean(S[ok][:, -1, 2]))
    return d


def _traces(res, ref=None, i=0, label=None, color="C0", with_measured=True):
    t = np.asarray(res.t)
    s_i = np.asarray(res.states)[i].copy()
    u_i = np.asarray(res.currents)[i].copy()
    m_i = np.asarray(res.measured)[i, :, 0].copy() if with_measured else None
    over = np.nonzero(np.abs(s_i[:, 0]) > FALL_DRAW_LIMIT)[0]
    if len(over):  # a fallen env is held where it fell: draw it only up to the fall
        k = int(over[0]) + 1
        s_i[k:] = np.nan
        u_i[k - 1 :] = np.nan
        if m_i is not None:
            m_i[k - 1 :] = np.nan
    out = [Trace(t, s_i, u_i, label=label, color=color, lw=1.0, measured_phi=m_i)]
    if ref is not None:
        out.append(_noise_free(ref, lw=1.2))
    return out


def study_4_9(ctx: Context) -> Section:
    seeds = 8 if ctx.quick else 64
    t30, t60 = (15.0, 30.0) if ctx.quick else (30.0, 60.0)
    ref500 = _batch(ctx, 0.0, 500.0, t60, 1)
    ref3000 = _batch(ctx, 0.0, 3000.0, t60, 1)
    r2 = _batch(ctx, 2.0, 500.0, t60, seeds, seed=1)
    r5 = _batch(ctx, 5.0, 500.0, t60, seeds, seed=1)
    r2k = _batch(ctx, 2.0, 3000.0, t60, seeds, seed=1)
    r20 = _batch(ctx, 20.0, 500.0, t60, seeds, seed=1)
    r20free = _batch(ctx, 20.0, 500.0, t60, seeds, seed=1, max_current=None)
    x500 = np.asarray(ref500.states)[0, :, 2]
    x3000 = np.asarray(ref3000.states)[0, :, 2]
    s2, s5, s2k = _stats(r2, x500), _stats(r5, x500), _stats(r2k, x3000)
    s20, s20f = _stats(r20, x500), _stats(r20free, x500)
    n30 = int(round(t30 / r2.record_period))

    def cut(res, n):
        class _Cut:
            pass

        c = _Cut()
        c.t = np.asarray(res.t)[: n + 1]
        c.states = np.asarray(res.states)[:, : n + 1]
        c.currents = np.asarray(res.currents)[:, :n]
        c.measured = np.asarray(res.measured)[:, :n]
        return c

    f18 = state_figure(
        _traces(cut(r2, n30), cut(ref500, n30), label="2 deg noise (one seed)"),
        f"4.9 Noise of 2 deg (std) on measured phi, 500 N kick, {fmt(t30)} s (Figure 18)",
        ctx.path("fig_4_9_noise_2deg.png"),
        note="grey: the noisy phi the controller sees; blue: true state.",
    )
    tr19 = _traces(r5, None, label="5 deg noise", color="C1", with_measured=False) + _traces(
        r2, ref500, label="2 deg noise", color="C0", with_measured=False
    )
    f19 = state_figure(
        tr19, f"4.9 Noise of 2 and 5 deg over {fmt(t60)} s, 500 N kick (Figure 19)", ctx.path("fig_4_9_noise_long.png")
    )
    f20 = state_figure(
        _traces(cut(r2k, n30), cut(ref3000, n30), label="2 deg noise, 3000 N", with_measured=False),
        f"4.9 Noise of 2 deg with a 3000 N kick, {fmt(t30)} s (Figure 20)",
        ctx.path("fig_4_9_noise_3000N.png"),
    )
    f21 = state_figure(
        _traces(cut(r20free, n30), None, label="no current limit", color="C2", with_measured=False)
        + _traces(cut(r20, n30), None, label="|u| <= 50 A", color="C3", with_measured=False),
        f"4.9 Noise of 20 deg, 500 N kick, {fmt(t30)} s (Figure 21)",
        ctx.path("fig_4_9_noise_20deg.png"),
        note="a run that falls (|phi| > 1.5 rad) is drawn up to the fall.",
    )

    def row(name, s):
        if s.get("phi_std") is None:
            return [name, f"{s['fell']}/{s['n']}", "", "", "", "", ""]
        sp = s["x_spread"]
        return [
            name,
            f"{s['fell']}/{s['n']}",
            s["phi_std"],
            s["xdot_std"],
            s["u_std"],
            fmt(sp.get(t30, np.nan), 3),
            fmt(sp.get(t60, np.nan), 3),
        ]

    table = md_table(
        [
            "setup",
            "fell",
            "std phi (deg)",
            "std xdot (m/s)",
            "std u (A)",
            f"spread of x at {fmt(t30)} s (m)",
            f"spread of x at {fmt(t60)} s (m)",
        ],
        [
            row("2 deg, 500 N", s2),
            row("5 deg, 500 N", s5),
            row("2 deg, 3000 N", s2k),
            row("20 deg, 500 N, |u| <= 50 A", s20),
            row("20 deg, 500 N, no limit", s20f),
        ],
    )
    # Random-walk prediction: a constant phi error e gives xdot = g e at steady state (4.8.4), so
    # white noise of std sigma sampled every T_s makes x diffuse with variance g^2 sigma^2 T_s t.
    # Checked on a larger batch that records only every 0.5 s.
    p = ctx.params
    g_dc = -ctx.K0[0] / (p.viscous_friction / p.torque_per_amp + ctx.K0[3])
    sigma = 2.0 / DEG
    walkers = 32 if ctx.quick else 256
    rw = _batch(ctx, 2.0, 500.0, t60, walkers, seed=10_000, record_every=250)
    x_rw = np.asarray(rw.states)[:, :, 2] - np.interp(np.asarray(rw.t), np.asarray(ref500.t), x500)
    t_rw = np.asarray(rw.t)
    spread = {tc: float(np.std(x_rw[:, int(np.argmin(np.abs(t_rw - tc)))])) for tc in (t30, t60)}
    pred = {tc: abs(g_dc) * sigma * np.sqrt(0.002 * tc) for tc in (t30, t60)}
    se = {tc: spread[tc] / np.sqrt(2 * (walkers - 1)) for tc in (t30, t60)}
    consistent = all(abs(spread[tc] - pred[tc]) <= 2.5 * se[tc] for tc in (t30, t60))
    fall_times = s20["fall_t"]
    # Fraction of the control steps (before any fall) at which the 20 deg runs saturate.
    U20 = np.asarray(r20.currents)
    fs = np.asarray(r20.fall_step)
    live = np.arange(U20.shape[1])[None, :] * 5 < np.where(fs >= 0, fs, np.iinfo(np.int64).max)[:, None]
    sat_frac = float(np.mean(np.abs(U20[live]) >= 50.0 - 1e-9))
    sec = Section("4.9", "Effect of noise in the state measurement")
    sec.setup = (
        f"K as in 4.2 (no position control), |u| <= 50 A, 2 ms control; white Gaussian noise of the "
        f"given standard deviation added to the measured phi at every control step (`noise_std`). "
        f"500 N kick at t = 0 unless stated (the report's 4.9.1 uses 500 N; its 4.9 says the force was "
        f"'increased to 3000 N' for Figure 20). {seeds} noise seeds per setup; the figures show one. "
        f"'Spread of x' is the standard deviation over seeds of x minus the noise-free x."
    )
    sec.figures = [
        (f18, "2 deg noise over 30 s (the report's Figure 18)."),
        (f19, "2 and 5 deg over 60 s (the report's Figure 19)."),
        (f20, "2 deg noise with a 3000 N kick (the report's Figure 20)."),
        (f21, "20 deg noise (the report's Figure 21)."),
    ]
    sec.report_says = [
        "2 deg: stays stable, but x keeps changing and u changes randomly; everything shows random oscillations.",
        "Over 60 s x wanders randomly around zero instead of drifting one way; 5 deg is still stable "
        "with larger wandering.",
        "With 3000 N the same, after a larger initial displacement.",
        "20 deg: the system blows up.",
    ]
    sec.ours = [
        f"2 deg: {s2['fell']}/{s2['n']} fall; true phi has std {fmt(s2['phi_std'], 3)} deg, the current "
        f"std {fmt(s2['u_std'], 3)} A. 5 deg: {s5['fell']}/{s5['n']} fall, u std {fmt(s5['u_std'], 3)} A, "
        f"x spread at {fmt(t60)} s {fmt(s5['x_spread'][t60], 3)} m vs {fmt(s2['x_spread'][t60], 3)} m at 2 deg.",
        f"With 2 deg the spread of x over {walkers} further seeds grows from {fmt(spread[t30], 3)} +- "
        f"{fmt(se[t30], 2)} m at {fmt(t30)} s to {fmt(spread[t60], 3)} +- {fmt(se[t60], 2)} m at "
        f"{fmt(t60)} s. A random walk driven through the DC gain xdot/phi_error = {fmt(g_dc, 4)} m/s "
        f"per rad predicts |g| sigma sqrt(T_s t) = {fmt(pred[t30], 3)} and {fmt(pred[t60], 3)} m: "
        + ("consistent within 2.5 standard errors. " if consistent else "not within 2.5 standard errors. ")
        + "Nothing pulls x back: K has no x gain.",
        f"3000 N with 2 deg: {s2k['fell']}/{s2k['n']} fall; mean final x {fmt(s2k['x_mean_end'], 3)} m "
        f"(noise-free {fmt(x3000[-1], 3)} m), spread {fmt(s2k['x_spread'][t60], 3)} m.",
        f"20 deg with the 50 A limit: {s20['fell']}/{s20['n']} fall"
        + (
            f", after {fmt(float(np.min(fall_times)), 3)}-{fmt(float(np.max(fall_times)), 3)} s "
            f"(median {fmt(float(np.median(fall_times)), 3)} s)"
            if fall_times is not None
            else ""
        )
        + f". Without the limit: {s20f['fell']}/{s20f['n']} fall (u std {fmt(s20f.get('u_std', np.nan), 3)} A).",
    ]
    sec.tables = [table]
    sec.notes = [
        f"The report's 'x oscillates around the zero position' is one sample path. Over {seeds} seeds the "
        f"mean final x is {fmt(s2['x_mean_end'], 3)} m (noise-free {fmt(x500[-1], 3)} m) while the "
        + ("spread keeps growing like sqrt(t)" if consistent else "spread keeps growing")
        + ": x has no restoring force, so it does not settle anywhere.",
        "The 20 deg blow-up needs the current limit: the linear loop without saturation only shakes "
        f"(the noise enters linearly), while with the limit the current sits at +-50 A in "
        f"{fmt(100 * sat_frac, 3)} % of the control steps before the fall (sampled every 10 ms), the loop loses its "
        "authority and the robot falls.",
    ]
    ctx.key(
        f"4.9: 2 deg noise: {s2['fell']}/{s2['n']} fall, u std {fmt(s2['u_std'], 3)} A, x spread "
        f"{fmt(spread[t60], 3)} m at {fmt(t60)} s over {walkers} seeds (random walk: "
        f"{fmt(pred[t60], 3)} m); 20 deg with the 50 A limit: "
        f"{s20['fell']}/{s20['n']} fall (without the limit {s20f['fell']}/{s20f['n']})."
    )
    return sec


def study_4_9_1(ctx: Context) -> Section:
    seeds = 8 if ctx.quick else 32
    duration = 15.0 if ctx.quick else 30.0
    raw = _batch(ctx, 2.0, 500.0, duration, seeds, seed=1)
    kal = _batch(ctx, 2.0, 500.0, duration, seeds, seed=1, kalman=True)
    ref = _batch(ctx, 0.0, 500.0, duration, 1)
    raw20 = _batch(ctx, 20.0, 500.0, duration, seeds, seed=1)
    kal20 = _batch(ctx, 20.0, 500.0, duration, seeds, seed=1, kalman=True)
    xr = np.asarray(ref.states)[0, :, 2]
    sr, sk = _stats(raw, xr), _stats(kal, xr)
    s20r, s20k = _stats(raw20, xr), _stats(kal20, xr)
    S = np.asarray(kal.states)
    E = np.asarray(kal.estimated)
    est_err = float(np.sqrt(np.mean((E[:, :, 0] - S[:, :-1, 0]) ** 2))) * DEG
    est_err_d = float(np.sqrt(np.mean((E[:, :, 1] - S[:, :-1, 1]) ** 2))) * DEG
    traces = [
        Trace(
            np.asarray(raw.t),
            np.asarray(raw.states)[0],
            np.asarray(raw.currents)[0],
            label="unfiltered",
            color="C1",
            lw=0.9,
        ),
        Trace(np.asarray(kal.t), S[0], np.asarray(kal.currents)[0], label="Kalman (eq. 28)", color="C0", lw=1.2),
        _noise_free(ref, lw=1.0),
    ]
    fig = state_figure(
        traces,
        "4.9.1 2 deg phi noise, 500 N kick: with and without the Kalman filter (Figure 22)",
        ctx.path("fig_4_9_1_kalman.png"),
    )

    def cmp(a, b, key):
        return f"{fmt(a[key], 3)} -> {fmt(b[key], 3)}"

    ctx.key(
        f"4.9.1: Kalman filter (eq. 28) cuts the current std from {fmt(sr['u_std'], 3)} to "
        f"{fmt(sk['u_std'], 3)} A at 2 deg noise; x spread {fmt(sr['x_spread'][duration], 3)} -> "
        f"{fmt(sk['x_spread'][duration], 3)} m; at 20 deg {s20r['fell']}/{s20r['n']} -> "
        f"{s20k['fell']}/{s20k['n']} fall."
    )
    sec = Section("4.9.1", "Filtering the noise in the state measurement")
    sec.setup = (
        f"As 4.9 with 2 deg noise and a 500 N kick, {fmt(duration)} s, {seeds} seeds; the controller "
        "uses the Kalman estimate of [phi, phidot] from the filter of eq. 28 (A = [[1, T_s], [0, 1]], "
        "C = I, Q = 1e-3 I, R = I, T_s = 2 ms; `rollout(..., kalman=True)`), x and xdot as measured."
    )
    sec.figures = [(fig, "One seed with and without the filter (the report's Figure 22).")]
    sec.report_says = [
        "With the filter the disturbances in the states are much smaller, the wandering of x "
        "is much reduced and the disturbance in u is minimised."
    ]
    sec.ours = [
        f"Unfiltered -> filtered (std after 5 s): u {cmp(sr, sk, 'u_std')} A, phi "
        f"{cmp(sr, sk, 'phi_std')} deg, phidot {cmp(sr, sk, 'phidot_std')} deg/s, xdot "
        f"{cmp(sr, sk, 'xdot_std')} m/s; spread of x at {fmt(duration)} s "
        f"{fmt(sr['x_spread'][duration], 3)} -> {fmt(sk['x_spread'][duration], 3)} m.",
        f"RMS estimation error of the filter: phi {fmt(est_err, 3)} deg (measurement noise 2 deg), "
        f"phidot {fmt(est_err_d, 3)} deg/s.",
        f"At 20 deg noise (|u| <= 50 A): unfiltered {s20r['fell']}/{s20r['n']} fall, filtered "
        f"{s20k['fell']}/{s20k['n']} fall.",
    ]
    sec.notes = [
        "The filter mostly removes the current chatter; the true tilt was already small because the "
        "plant itself low-passes the noisy current.",
        f"The x wandering {'shrinks' if sk['x_spread'][duration] < sr['x_spread'][duration] else 'does not shrink'} "
        "with the filter here. x is driven by the low-frequency part of the noise, which the filter "
        "(a random-walk velocity model with a slow gain, Q/R = 1e-3) passes; the report's 'much more "
        "stabilised' x is from one run.",
    ]
    return sec
