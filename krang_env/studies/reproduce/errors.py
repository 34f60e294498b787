"""Section 4.8 of the report: gains designed from wrong m, I or l, and a biased phi measurement
(COM estimation error) with and without position control."""

from __future__ import annotations

import numpy as np

from krang_env.control.settling import settling_time

from .common import DEG, KICK_DURATION, RAD, Context, Section, fit_slope, fmt, md_table, peak, settled
from .figures import Trace, state_figure, sweep_colors, traces_from_rollout
from .gains import lqr_gain

FACTORS = np.linspace(0.2, 1.8, 10)
FIELDS = [
    ("4.8.1", "body_mass", "m", "mass of the rod m"),
    ("4.8.2", "body_inertia", "I", "inertia of the rod I"),
    ("4.8.3", "com_height", "l", "COM distance l"),
]
REPORT_TEXT = {
    "body_mass": [
        "Little change except when m is modelled much too small: smaller m_model gives higher "
        "peaks, more overshoot, larger displacement and longer settling; larger m_model the "
        "opposite for the states, but for u higher peaks, overshoots and settling. The "
        "differences are small."
    ],
    "body_inertia": [
        "Little change except when I_model is very small, which gives oscillations in the states and the control input."
    ],
    "com_height": [
        "Little change except when l_model is very small: smaller peaks and overshoots in "
        "the states, but very high motor currents."
    ],
}
BIASES_DEG = np.linspace(0.5, 5.0, 15)


def _model_error(ctx: Context, key, field, sym, desc, duration) -> tuple[Section, list]:
    true = getattr(ctx.params, field)
    designs = []
    for f in FACTORS:
        k = lqr_gain(ctx.params.replace(**{field: true * f}))
        k[2] = 0.0
        designs.append(k)
    gains = np.array(designs)
    cfg = ctx.config(max_current=None)
    res = ctx.rollout(
        gains, np.zeros((len(FACTORS), 4)), duration, cfg, record_every=5, impulse=(2000.0, 0.0, KICK_DURATION)
    )
    t, S, U = np.asarray(res.t), np.asarray(res.states), np.asarray(res.currents)
    labels = [f"{100 * f:.0f} %" for f in FACTORS]
    fig = state_figure(
        traces_from_rollout(res, labels, colors=sweep_colors(len(FACTORS), "coolwarm")),
        f"{key} Gains from {sym}_model = 20-180 % of the true {sym}, nominal plant, 2000 N, no limit",
        ctx.path(f"fig_{key.replace('.', '_')}_{sym}_error.png"),
        legend_title=f"{sym}_model / {sym}",
    )
    rows, metrics = [], []
    for f, g, s, u, fell in zip(FACTORS, gains, S, U, res.fell):
        poles = np.linalg.eigvals(ctx.A - ctx.B @ g.reshape(1, 4))
        poles = poles[np.abs(poles) > 1e-9]
        m = dict(
            f=f,
            K=g,
            phi=peak(s[:, 0]) * DEG,
            x=s[-1, 2],
            u=peak(u),
            u_min=float(np.min(u)),
            ts=settling_time(t, s),
            t_end=t[-1],
            re=float(np.max(poles.real)),
            fell=bool(fell),
            damp=float(np.min(-poles.real / np.abs(poles))),
        )
        metrics.append(m)
        unst = m["re"] > 0 or m["fell"]
        rows.append(
            [
                f"{100 * f:.0f} %",
                fmt(g[0], 4),
                fmt(g[1], 4),
                fmt(g[3], 4),
                "falls" if unst else fmt(m["phi"], 4),
                "" if unst else fmt(m["x"], 4),
                m["u"],
                m["u_min"],
                "falls" if unst else settled(m["ts"], m["t_end"]),
                fmt(m["damp"], 3),
            ]
        )
    sec = Section(key, f"Effect of modelling error in {desc.split()[-1]}")
    sec.figures = [(fig, f"Responses with gains designed for {sym}_model = 20 %...180 % of {sym}.")]
    sec.report_says = REPORT_TEXT[field]
    nom, hi = metrics[int(np.argmin(np.abs(FACTORS - 1.0)))], metrics[-1]
    unstable = [f"{100 * m['f']:.0f} %" for m in metrics if m["re"] > 0 or m["fell"]]
    stable = [m for m in metrics if not (m["re"] > 0 or m["fell"])]
    phis = np.array([abs(m["phi"]) for m in stable])
    us = np.array([abs(m["u"]) for m in stable])
    xs = np.array([m["x"] for m in stable])
    sec.ours = [
        (
            f"{len(stable)} of {len(FACTORS)} designs stabilise the true plant; "
            + (
                f"{sym}_model = {', '.join(unstable)} gives an unstable closed loop (the robot falls)."
                if unstable
                else "none falls."
            )
            + f" Least damping ratio over the stable designs: {fmt(min(m['damp'] for m in stable), 3)}."
        ),
        f"Smallest stable design ({100 * stable[0]['f']:.0f} %): peak phi {fmt(stable[0]['phi'], 3)} deg, "
        f"peak u {fmt(stable[0]['u'], 3)} A, x final {fmt(stable[0]['x'], 3)} m, settling "
        f"{settled(stable[0]['ts'], stable[0]['t_end'])}, damping {fmt(stable[0]['damp'], 3)}. 180 %: "
        f"{fmt(hi['phi'], 3)} deg, {fmt(hi['u'], 3)} A, {fmt(hi['x'], 3)} m, "
        f"{settled(hi['ts'], hi['t_end'])}, damping {fmt(hi['damp'], 3)}. Near 100 % "
        f"({100 * nom['f']:.0f} %): {fmt(nom['phi'], 3)} deg, {fmt(nom['u'], 3)} A, {fmt(nom['x'], 3)} m.",
        f"Across the stable designs: |peak phi| {fmt(phis.min(), 3)}-{fmt(phis.max(), 3)} deg, "
        f"|peak u| {fmt(us.min(), 3)}-{fmt(us.max(), 3)} A, x final {fmt(xs.min(), 3)}-"
        f"{fmt(xs.max(), 3)} m.",
    ]
    first = stable[0]

    def change(key, absval=False):
        a, b = first[key], hi[key]
        if absval:
            a, b = abs(a), abs(b)
        return f"{fmt(a, 3)} -> {fmt(b, 3)}"

    sec.notes = [
        (
            f"The report: large effects only for very small model values. Here {sym}_model = "
            f"{', '.join(unstable)} does not just degrade the response: the closed loop is unstable."
            if unstable
            else "The report: large effects only for very small model values. Here every design is stable; the "
            f"smallest ({100 * first['f']:.0f} %) is the least damped."
        ),
        f"From the smallest stable design ({100 * first['f']:.0f} %) to 180 %: |peak phi| "
        f"{change('phi', True)} deg, x final {change('x')} m, |peak u| {change('u', True)} A, "
        f"least damping ratio {change('damp')}.",
    ]
    ctx.model_error = getattr(ctx, "model_error", {})
    ctx.model_error[sym] = dict(unstable=unstable, metrics=metrics)
    sec.tables = [
        md_table(
            [
                "model / true",
                "K_phi",
                "K_phidot",
                "K_xdot",
                "peak phi (deg)",
                "x final (m)",
                "peak u (A)",
                "min u (A)",
                "settling (2 %)",
                "least damping ratio of the poles",
            ],
            rows,
        )
    ]
    return sec, metrics


def _bias_runs(ctx: Context, gain_sets, duration):
    """Runs every gain set at each bias; returns t, states (B, G, R+1, 4), currents (B, G, R)."""
    S, U = [], []
    for bias in BIASES_DEG:
        cfg = ctx.config(max_current=50.0, phi_bias=float(bias * RAD))
        res = ctx.rollout(np.array(gain_sets), np.zeros((len(gain_sets), 4)), duration, cfg, record_every=50)
        S.append(np.asarray(res.states))
        U.append(np.asarray(res.currents))
        t = np.asarray(res.t)
    return t, np.array(S), np.array(U)


def _bias_study(ctx: Context, duration) -> Section:
    kp400 = np.array([-400.0, -134.0, -1.0, ctx.K[3]])
    sets = [ctx.K0, ctx.K, kp400 * np.array([1, 1, 0, 1]), kp400]
    names = [
        "LQR, no position control",
        "LQR, position control",
        "K_P 400 / K_D 134, no position control",
        "K_P 400 / K_D 134, position control",
    ]
    t, S, U = _bias_runs(ctx, sets, duration)
    colors = sweep_colors(len(BIASES_DEG), "plasma")
    labels = [f"{b:.2f} deg" for b in BIASES_DEG]
    figs = []
    for g, tag, fignum in [(0, "without", 16), (1, "with", 17)]:
        traces = []
        for i in range(len(BIASES_DEG)):
            traces.append(Trace(t, S[i, g], U[i, g], label=labels[i], color=colors[i], lw=1.1))
        figs.append(
            state_figure(
                traces,
                f"4.8.4 phi bias 0.5-5 deg {tag} position control (Figure {fignum})",
                ctx.path(f"fig_4_8_4_bias_{tag}_position.png"),
                legend_title="phi bias (phi_hat - phi)",
                xlim=min(60.0, float(t[-1])),
                note=f"first 60 s of {fmt(float(t[-1]))} s shown" if t[-1] > 60.0 else "",
            )
        )
    b_over_kf = ctx.params.viscous_friction / ctx.params.torque_per_amp
    checkpoints = [10.0, 20.0, 30.0, t[-1]]

    def slopes(g, idx):
        out = {}
        for name, comp, scale in [("phi", 0, DEG), ("xdot", 3, 1.0), ("x", 2, 1.0)]:
            out[name] = fit_slope(BIASES_DEG, S[:, g, idx, comp] * scale)
        iu = min(idx, U.shape[2] - 1)
        out["u"] = fit_slope(BIASES_DEG, U[:, g, iu])
        return out

    table_rows = []
    final = {}
    for g, name in enumerate(names):
        for tc in checkpoints:
            idx = int(np.argmin(np.abs(t - tc)))
            sl = slopes(g, idx)
            if tc == t[-1]:
                final[g] = sl
            table_rows.append(
                [
                    name,
                    fmt(t[idx], 3),
                    fmt(sl["phi"][0], 3),
                    fmt(sl["xdot"][0], 3),
                    fmt(sl["u"][0], 3),
                    fmt(sl["x"][0], 3),
                ]
            )
    # Closed-form steady states.
    pred = {}
    for g, k in enumerate(sets):
        if k[2] == 0.0:
            v = -k[0] * RAD / (b_over_kf + k[3])  # m/s per deg of bias
            pred[g] = dict(xdot=v, u=b_over_kf * v, phi=0.0, x=None)
        else:
            pred[g] = dict(xdot=0.0, u=0.0, phi=0.0, x=-k[0] / k[2] * RAD)
    # When do the transient slopes stand in the report's ratio u/xdot = 1.01/0.8?
    report_ratio = 1.01 / 0.8
    at_ratio = {}
    for g in (0, 2):
        for idx in range(1, U.shape[2]):
            xs_ = fit_slope(BIASES_DEG, S[:, g, idx, 3])[0]
            us_ = fit_slope(BIASES_DEG, U[:, g, idx])[0]
            if t[idx] > 1.0 and xs_ != 0 and us_ / xs_ <= report_ratio:
                at_ratio[g] = (t[idx], xs_, us_)
                break
    closest = min(at_ratio, key=lambda g: np.hypot(at_ratio[g][1] + 0.8, at_ratio[g][2] + 1.01)) if at_ratio else None
    i30 = int(np.argmin(np.abs(t - 30.0)))
    res30 = slopes(1, i30)
    sec = Section("4.8.4", "Modelling error in the centre of mass (error in phi)")
    sec.setup = (
        f"Zero initial state, no kick, |u| <= 50 A, {fmt(t[-1])} s; the controller sees "
        f"phi_hat = phi + phi_tilde with phi_tilde = {fmt(BIASES_DEG[0])}-{fmt(BIASES_DEG[-1])} deg "
        f"({len(BIASES_DEG)} values; `phi_bias` of the task config). Without position control K = "
        f"[{', '.join(fmt(k, 5) for k in ctx.K0)}]; with it the full LQR K (x gain "
        f"{fmt(ctx.K[2], 3)}). Slopes are least-squares fits through the origin over the "
        f"{len(BIASES_DEG)} biases, per degree of bias, with phi in degrees and x, xdot, u in SI "
        "(m, m/s, A); this is our reading of the report's 'phi_tilde in degrees'. We also run the report's "
        "4.5 'optimum' K_P = 400, K_D = 134 (same xdot gain, x gain -1 with position control), "
        "because the report's x slope points to it."
    )
    sec.figures = [
        (figs[0], "Bias without position control (the report's Figure 16)."),
        (figs[1], "Bias with position control (the report's Figure 17)."),
    ]
    sec.report_says = [
        "Without position control: the robot first tilts to phi = -phi_tilde, then returns to phi = 0 "
        "while a steady xdot absorbs the bias; xdot_inf = -0.8 phi_tilde and u_inf = -1.01 phi_tilde "
        "(phi_tilde in degrees).",
        "With position control: a steady x absorbs the bias, u_inf is ten times smaller; "
        "phi_inf = -0.0076 phi_tilde, u_inf = -0.02 phi_tilde, x_inf = -7 phi_tilde.",
    ]
    f0, f1, f2, f3 = final[0], final[1], final[2], final[3]
    ctx.key(
        f"4.8.4: per degree of phi bias, no position control: xdot_inf {fmt(f0['xdot'][0], 4)} m/s, "
        f"u_inf {fmt(f0['u'][0], 4)} A (the report: -0.8, -1.01); with position control x_inf "
        f"{fmt(f1['x'][0], 4)} m (the report: -7; K_P = 400 with K_x = -1 gives {fmt(f3['x'][0], 4)}), phi_inf "
        f"{fmt(f1['phi'][0], 2)}, u_inf {fmt(f1['u'][0], 2)} (the report: -0.0076, -0.02)."
    )
    min_phi = float(np.min(S[-1, 0, :, 0])) * DEG
    sec.ours = [
        f"Without position control (LQR): xdot_inf = {fmt(f0['xdot'][0], 4)} phi_tilde m/s "
        f"(R^2 {fmt(f0['xdot'][1], 4)}), u_inf = {fmt(f0['u'][0], 4)} phi_tilde A, phi_inf = "
        f"{fmt(f0['phi'][0], 3)} phi_tilde. Closed form (steady state of eqs. 24-25: K_f u = b xdot, phi "
        f"= 0, u = -K s_hat): xdot_inf = {fmt(pred[0]['xdot'], 4)}, u_inf = {fmt(pred[0]['u'], 4)} per deg. "
        f"The {fmt(BIASES_DEG[-1], 2)} deg run first tilts to {fmt(min_phi, 3)} deg (the report: the system "
        f"first makes phi equal to -phi_tilde, i.e. {fmt(-BIASES_DEG[-1], 2)} deg), then returns to phi = 0.",
        f"With position control (LQR): x_inf = {fmt(f1['x'][0], 4)} phi_tilde m (closed form "
        f"-K_phi/K_x = {fmt(pred[1]['x'], 4)} m per deg), phi_inf = {fmt(f1['phi'][0], 3)} phi_tilde, "
        f"u_inf = {fmt(f1['u'][0], 3)} phi_tilde A, xdot_inf = {fmt(f1['xdot'][0], 3)}.",
        f"K_P = 400, K_D = 134: without position control xdot_inf = {fmt(f2['xdot'][0], 4)}, u_inf = "
        f"{fmt(f2['u'][0], 4)} per deg; with it x_inf = {fmt(f3['x'][0], 4)} m per deg (closed form "
        f"{fmt(pred[3]['x'], 4)}).",
    ]
    sec.tables = [
        "Slopes per degree of bias at several times (phi in deg/deg, xdot m/s, u A, x m per deg of bias):",
        md_table(["gains", "t (s)", "phi", "xdot", "u", "x"], table_rows),
    ]
    sec.notes = [
        f"x slope with position control: the report's -7 m/deg is -K_phi/K_x for K_phi = -400, K_x = -1 "
        f"({fmt(pred[3]['x'], 3)} m/deg), not for the Q = I gain of 4.2 ({fmt(pred[1]['x'], 3)} m/deg). "
        "This is independent evidence that the report's later sections used K_P = 400 with a unit x gain.",
        f"At a true steady state K_f u = b xdot, so u_inf / xdot_inf = b / K_f = {fmt(b_over_kf, 3)} A "
        f"per m/s whatever the gains. The report's pair (-0.8, -1.01) has ratio {fmt(1.01 / 0.8, 3)}, "
        "which no steady state of this model has. During the transient the ratio falls from large "
        "values to b / K_f; it passes the report's ratio at "
        + "; ".join(
            f"t = {fmt(v[0], 3)} s for {names[g]} (slopes xdot {fmt(v[1], 3)}, u {fmt(v[2], 3)})"
            for g, v in at_ratio.items()
        )
        + f". So the report's pair is consistent with reading an unsettled run (closest: "
        f"{names[closest] if closest is not None else 'none'}), "
        "but we cannot tell which time or gains it used.",
        "With position control the exact steady state has phi = 0 and u = 0 (a steady x absorbs the "
        "whole bias); the report's small non-zero phi_inf and u_inf are consistent with a run that had "
        f"not fully settled: at t = {fmt(t[i30], 3)} s our LQR run with position control still shows "
        f"phi {fmt(res30['phi'][0], 3)} and u {fmt(res30['u'][0], 3)} per deg (the report: -0.0076 and -0.02).",
    ]
    return sec


def study_4_8(ctx: Context) -> Section:
    duration = 20.0 if ctx.quick else 40.0
    sec = Section("4.8", "Effect of modelling errors")
    sec.setup = (
        f"Gains from LQR (Q = I, R = 1, x gain zeroed) on a model whose m, I or l is "
        f"{', '.join(f'{100 * f:.0f}' for f in FACTORS)} % of the truth; the true plant is "
        f"nominal. 2000 N kick, no current limit (so that the current the design asks for "
        f"shows), {fmt(duration)} s."
    )
    sec.report_says = [
        "The modelling errors change the response little except for very small model "
        "values; the phi estimation error (4.8.4) matters most."
    ]
    subs = []
    for key, field, sym, desc in FIELDS:
        s, _ = _model_error(ctx, key, field, sym, desc, duration)
        subs.append(s)
    ctx.key(
        "4.8.1-4.8.3: gains designed for 20-180 % of the true value; unstable designs: "
        + "; ".join(f"{sym}: {', '.join(v['unstable']) or 'none'}" for sym, v in ctx.model_error.items())
        + "."
    )
    subs.append(_bias_study(ctx, 40.0 if ctx.quick else 120.0))
    sec.subsections = subs
    return sec
