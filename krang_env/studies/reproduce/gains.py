"""Sections 4.5 and 4.6 of the report: sweeps of the balance gains K_P, K_D and the LQR gains as
functions of the body inertia I and the COM distance l."""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq, least_squares

import krang_env as ke
from krang_env.control.settling import settling_time

from .common import DEG, DPI, KICK_DURATION, Context, Section, fmt, md_table, settled
from .figures import plt, state_figure, traces_from_rollout

KP_VALUES = np.arange(250.0, 651.0, 50.0)
KD_VALUES = np.arange(14.0, 375.0, 30.0)
REPORT_KP, REPORT_KD = 400.0, 134.0


def lqr_gain(params, Q=None, R=1.0) -> np.ndarray:
    A, B = ke.linearize(params)
    return np.asarray(ke.lqr(A, B, np.eye(4) if Q is None else Q, R)[0]).ravel()


def significant_sign_changes(v: np.ndarray, frac: float = 0.05) -> int:
    """Sign changes of ``v`` counted only across samples with ``|v| > frac * max|v|``: the
    number of half-cycles of visible oscillation after the first swing."""
    v = np.asarray(v)
    big = v[np.abs(v) > frac * np.max(np.abs(v))]
    return int(np.sum(np.sign(big[1:]) != np.sign(big[:-1])))


def _sweep(ctx: Context, gains: np.ndarray, duration: float):
    cfg = ctx.config(max_current=50.0)
    res = ctx.rollout(
        gains, np.zeros((len(gains), 4)), duration, cfg, record_every=5, impulse=(2000.0, 0.0, KICK_DURATION)
    )
    t, S, U = np.asarray(res.t), np.asarray(res.states), np.asarray(res.currents)
    out = []
    for i, g in enumerate(gains):
        s = S[i]
        poles = np.linalg.eigvals(ctx.A - ctx.B @ g.reshape(1, 4))
        poles = poles[np.abs(poles) > 1e-9]  # drop the x integrator (x gain is 0)
        out.append(
            dict(
                fell=bool(res.fell[i]),
                ts=settling_time(t, s) if not res.fell[i] else np.nan,
                t_end=t[-1],
                phi_max=np.max(s[:, 0]) * DEG,
                phi_min=np.min(s[:, 0]) * DEG,
                x=s[-1, 2],
                u_max=np.max(U[i]),
                u_min=np.min(U[i]),
                osc=significant_sign_changes(s[:, 0]),
                re=float(np.max(poles.real)),
            )
        )
    return res, out


def _rows(values, metrics):
    rows = []
    for v, m in zip(values, metrics):
        rows.append(
            [
                f"{v:.0f}",
                "falls" if m["fell"] else settled(m["ts"], m["t_end"]),
                m["phi_max"],
                m["phi_min"],
                m["osc"],
                m["x"],
                m["u_max"],
                m["u_min"],
                fmt(m["re"], 3),
            ]
        )
    return md_table(
        [
            "gain",
            "settling (2 %)",
            "max phi (deg)",
            "min phi (deg)",
            "phi sign changes",
            "x final (m)",
            "max u (A)",
            "min u (A)",
            "max Re(pole) (1/s)",
        ],
        rows,
    )


def _find_400_134(ctx: Context) -> tuple[str, list[str]]:
    """Which LQR setups give K_P = 400 (and what K_D comes with it)."""
    p = ctx.params
    rows, findings = [], []

    def add(name, K):
        rows.append([name] + [fmt(k, 5) for k in K] + [fmt(K[1] / K[0], 3)])

    add("Q = I, R = 1 (nominal; 4.2)", ctx.K)
    qx = brentq(lambda q: lqr_gain(p, np.diag([1, 1, q, 1]))[0] + REPORT_KP, 1.0, 1e6)
    Kx = lqr_gain(p, np.diag([1, 1, qx, 1]))
    add(f"Q = diag(1, 1, {fmt(qx, 4)}, 1)", Kx)
    qv = brentq(lambda q: lqr_gain(p, np.diag([1, 1, 1, q]))[0] + REPORT_KP, 1.0, 1e7)
    Kv = lqr_gain(p, np.diag([1, 1, 1, qv]))
    add(f"Q = diag(1, 1, 1, {fmt(qv, 4)})", Kv)
    qp = brentq(lambda q: lqr_gain(p, np.diag([q, 1, 1, 1]))[0] + REPORT_KP, 1.0, 1e9)
    Kp = lqr_gain(p, np.diag([qp, 1, 1, 1]))
    add(f"Q = diag({fmt(qp, 4)}, 1, 1, 1)", Kp)
    Rr = brentq(lambda r: lqr_gain(p, None, r)[0] + REPORT_KP, 1e-8, 1.0)
    Kr = lqr_gain(p, None, Rr)
    add(f"Q = I, R = {fmt(Rr, 4)}", Kr)
    Kf = lqr_gain(p.replace(torque_per_amp=p.torque_per_amp / 2))
    add(f"Q = I, R = 1, K_f = {fmt(p.torque_per_amp / 2, 3)} (one wheel)", Kf)

    def res(z):
        I, l = np.exp(z)
        k = lqr_gain(p.replace(body_inertia=I, com_height=l))
        return [k[0] / REPORT_KP + 1.0, k[1] / REPORT_KD + 1.0]

    fit = least_squares(res, np.log([p.body_inertia, p.com_height]))
    I_fit, l_fit = np.exp(fit.x)
    Kil = lqr_gain(p.replace(body_inertia=I_fit, com_height=l_fit))
    add(f"Q = I, R = 1, I = {fmt(I_fit, 4)} kg m^2, l = {fmt(l_fit, 4)} m", Kil)
    table = md_table(["LQR setup", "K_phi", "K_phidot", "K_x", "K_xdot", "K_D/K_P"], rows)
    findings = [
        f"Raising one weight (x, xdot or phi) or lowering R until K_P = 400 gives K_D = "
        f"{fmt(-Kx[1], 4)}, {fmt(-Kv[1], 4)}, {fmt(-Kp[1], 4)} and {fmt(-Kr[1], 4)} respectively, so a "
        f"heavy x or xdot weight comes within {fmt(100 * abs(-Kv[1] - REPORT_KD) / REPORT_KD, 2)} % of the "
        f"report's 134 but none gives it exactly. Halving K_f (a single wheel's 0.85 N m/A) gives "
        f"[{fmt(Kf[0], 4)}, {fmt(Kf[1], 4)}]. Exactly [-400, -134] with Q = I needs I = {fmt(I_fit, 4)} "
        f"kg m^2 and l = {fmt(l_fit, 4)} m, far from the listing's 30 and 0.25.",
        f"The K_D/K_P ratio 134/400 = {fmt(REPORT_KD / REPORT_KP, 3)} is close to what a heavy weight on "
        f"x or xdot produces ({fmt(Kx[1] / Kx[0], 3)}, {fmt(Kv[1] / Kv[0], 3)}); Q = I gives "
        f"{fmt(ctx.K[1] / ctx.K[0], 3)}. A heavy xdot weight also brings k_xdot = {fmt(Kv[3], 4)}; see "
        f"the alternative sweep below.",
    ]
    ctx.gain_alternatives = dict(qv=qv, Kv=Kv, qx=qx, Kx=Kx, Kf=Kf, I_fit=I_fit, l_fit=l_fit)
    return table, findings


def study_4_5(ctx: Context) -> Section:
    duration = 20.0 if ctx.quick else 60.0
    kv = ctx.K[3]
    g_kp = np.array([[-kp, -REPORT_KD, 0.0, kv] for kp in KP_VALUES])
    g_kd = np.array([[-REPORT_KP, -kd, 0.0, kv] for kd in KD_VALUES])
    res_p, m_p = _sweep(ctx, g_kp, duration)
    res_d, m_d = _sweep(ctx, g_kd, duration)
    fig_p = state_figure(
        traces_from_rollout(res_p, [f"K_P = {v:.0f}" for v in KP_VALUES]),
        f"4.5.1 K_P sweep, K_D = 134, k_xdot = {fmt(kv, 4)}, x gain 0, 2000 N, |u| <= 50 A (Figure 9)",
        ctx.path("fig_4_5_1_kp_sweep.png"),
        legend_title="K = [-K_P, -134, 0, k_xdot]",
    )
    fig_d = state_figure(
        traces_from_rollout(res_d, [f"K_D = {v:.0f}" for v in KD_VALUES]),
        f"4.5.2 K_D sweep, K_P = 400, k_xdot = {fmt(kv, 4)}, x gain 0, 2000 N, |u| <= 50 A (Figure 10)",
        ctx.path("fig_4_5_2_kd_sweep.png"),
        legend_title="K = [-400, -K_D, 0, k_xdot]",
    )
    table_alt, findings = _find_400_134(ctx)
    kv_alt = ctx.gain_alternatives["Kv"][3]
    g_alt = np.array([[-REPORT_KP, -kd, 0.0, kv_alt] for kd in KD_VALUES])
    res_a, m_a = _sweep(ctx, g_alt, duration)
    g_alt_p = np.array([[-kp, -REPORT_KD, 0.0, kv_alt] for kp in KP_VALUES])
    _, m_ap = _sweep(ctx, g_alt_p, duration)
    fig_a = state_figure(
        traces_from_rollout(res_a, [f"K_D = {v:.0f}" for v in KD_VALUES]),
        f"4.5.2 (alternative) K_D sweep with k_xdot = {fmt(kv_alt, 4)} (heavy xdot weight), 2000 N, |u| <= 50 A",
        ctx.path("fig_4_5_2_kd_sweep_alt.png"),
        legend_title="K = [-400, -K_D, 0, k_xdot]",
        xlim=min(duration, 20.0),
        note="runs that fall (|phi| > 1.5 rad) are drawn up to the fall.",
    )

    def settle_span(ms):
        v = [m["ts"] for m in ms if not m["fell"] and m["ts"] < m["t_end"] - 1e-9]
        return f"{fmt(min(v), 3)}-{fmt(max(v), 3)} s" if v else "not settled in the horizon"

    i250 = 0
    i400 = int(np.argmin(np.abs(KP_VALUES - 400)))
    i650 = len(KP_VALUES) - 1
    i134 = int(np.argmin(np.abs(KD_VALUES - 134)))
    unstable_d = [f"{v:.0f}" for v, m in zip(KD_VALUES, m_d) if m["re"] > 0 or m["fell"]]
    unstable_a = [f"{v:.0f}" for v, m in zip(KD_VALUES, m_a) if m["re"] > 0 or m["fell"]]
    sec = Section("4.5", "Effect of changing the control gains")
    sec.setup = (
        f"2000 N kick, |u| <= 50 A (the realistic loop of 4.3), zero initial state, {fmt(duration)} s. "
        "The report writes K_P 400 and K_D 134 as magnitudes of the (negative) phi and phidot gains "
        '("optimum -400", "-14 to -374"), so we use K = [-K_P, -K_D, 0, k_xdot]. The report never '
        f"states the xdot gain of these runs; we keep the LQR value k_xdot = {fmt(kv, 5)} of 4.2 and the "
        "x gain at 0 (no position control, as in 4.2). Because the report's 'optimum' 400/134 is not the "
        "Q = I gain of 4.2, we also tried to find the LQR setup that gives it (table below) and repeat "
        "the sweeps with the xdot gain that setup implies."
    )
    sec.figures = [
        (fig_p, "K_P sweep (the report's Figure 9)."),
        (fig_d, "K_D sweep (the report's Figure 10)."),
        (
            fig_a,
            "K_D sweep with the heavier xdot gain of the Q = diag(1,1,1,q) setup "
            "that gives K_P = 400 (first 20 s; unstable runs are drawn up to their fall).",
        ),
    ]
    sec.tables = [
        "Which LQR setup gives the report's K_P = 400, K_D = 134 (all with the nominal plant unless stated):",
        table_alt,
    ]
    p1 = Section("4.5.1", "Changing K_P")
    p1.report_says = [
        "K_P = 250: settling about 15 s, one and a half cycles of phi oscillation, about 1 m "
        "displacement, current peaks at 30 A and overshoots to -5 A.",
        "Up to the optimum 400: settling falls (best 6 s), oscillations go, displacement unchanged, "
        "current overshoot down to -1 A.",
        "Up to 650: settling as low as 2 s, displacement decreases a bit, current peaks up to 33 A, "
        "overshoot in phi and current grows.",
    ]
    a, b, c = m_p[i250], m_p[i400], m_p[i650]
    p1.ours = [
        f"With k_xdot = {fmt(kv, 4)}: K_P = 250: settling {settled(a['ts'], a['t_end'])}, "
        f"{a['osc']} phi sign changes, x final {fmt(a['x'], 3)} m, u from {fmt(a['u_min'], 3)} to "
        f"{fmt(a['u_max'], 3)} A. K_P = 400: settling {settled(b['ts'], b['t_end'])}, x final "
        f"{fmt(b['x'], 3)} m, u {fmt(b['u_min'], 3)} to {fmt(b['u_max'], 3)} A. K_P = 650: settling "
        f"{settled(c['ts'], c['t_end'])}, x final {fmt(c['x'], 3)} m, u {fmt(c['u_min'], 3)} to "
        f"{fmt(c['u_max'], 3)} A.",
        f"From K_P = 250 to 650 the phi dip goes from {fmt(a['phi_min'], 3)} to {fmt(c['phi_min'], 3)} deg "
        f"and x final from {fmt(a['x'], 3)} to {fmt(c['x'], 3)} m: with the xdot gain fixed the slow pole "
        f"moves (max Re {fmt(a['re'], 3)} to {fmt(c['re'], 3)} 1/s). The report instead reports settling "
        "time falling to 2 s and the displacement decreasing slightly as K_P grows.",
        f"With the heavier k_xdot = {fmt(kv_alt, 4)}: K_P = 250 / 400 / 650 settle in "
        f"{settled(m_ap[i250]['ts'], m_ap[i250]['t_end'])} / {settled(m_ap[i400]['ts'], m_ap[i400]['t_end'])} / "
        f"{settled(m_ap[i650]['ts'], m_ap[i650]['t_end'])}, x final {fmt(m_ap[i250]['x'], 3)} / "
        f"{fmt(m_ap[i400]['x'], 3)} / {fmt(m_ap[i650]['x'], 3)} m, peak u {fmt(m_ap[i250]['u_max'], 3)} / "
        f"{fmt(m_ap[i400]['u_max'], 3)} / {fmt(m_ap[i650]['u_max'], 3)} A.",
    ]
    p1.tables = [
        f"K_P sweep, k_xdot = {fmt(kv, 4)}:",
        _rows(KP_VALUES, m_p),
        f"K_P sweep, k_xdot = {fmt(kv_alt, 4)} (alternative):",
        _rows(KP_VALUES, m_ap),
    ]
    p2 = Section("4.5.2", "Changing K_D")
    p2.report_says = [
        "Settling time stays at 6 s and the displacement at 0.8 m for every K_D.",
        "Unstable for small K_D; oscillations shrink toward the optimum 134; increasing K_D further "
        "removes all overshoot but the current peak rises from 30 A to 50 A.",
    ]
    d0, d1, d2 = m_d[0], m_d[i134], m_d[-1]
    xs = np.array([m["x"] for m in m_d])
    a1, a2 = m_a[i134], m_a[-1]
    p2.ours = [
        f"With k_xdot = {fmt(kv, 4)}: stable for every K_D from 14 to 374 "
        f"({'none unstable' if not unstable_d else 'unstable: ' + ', '.join(unstable_d)}); x final "
        f"{fmt(xs.min(), 4)}-{fmt(xs.max(), 4)} m (almost independent of K_D, as in the report); phi "
        f"sign changes {d0['osc']} (K_D 14), {d1['osc']} (134), {d2['osc']} (374); peak u "
        f"{fmt(d0['u_max'], 3)}, {fmt(d1['u_max'], 3)}, {fmt(d2['u_max'], 3)} A.",
        f"With k_xdot = {fmt(kv_alt, 4)}: unstable for K_D = {', '.join(unstable_a) or 'none'}; "
        f"K_D = 134: settling {settled(a1['ts'], a1['t_end'])}, x final {fmt(a1['x'], 3)} m, peak u "
        f"{fmt(a1['u_max'], 3)} A; K_D = 374: settling {settled(a2['ts'], a2['t_end'])}, peak u "
        f"{fmt(a2['u_max'], 3)} A, min phi {fmt(a2['phi_min'], 3)} deg.",
        f"Settling across the stable K_D values: {settle_span(m_d)} (k_xdot {fmt(kv, 3)}), "
        f"{settle_span(m_a)} (k_xdot {fmt(kv_alt, 3)}).",
    ]
    p2.tables = [
        f"K_D sweep, k_xdot = {fmt(kv, 4)}:",
        _rows(KD_VALUES, m_d),
        f"K_D sweep, k_xdot = {fmt(kv_alt, 4)} (alternative):",
        _rows(KD_VALUES, m_a),
    ]
    x134 = m_d[i134]["x"]
    alt = ctx.gain_alternatives
    ctx.key(
        f"4.5: K_P 400 / K_D 134 is not the Q = I gain; Q = diag(1, 1, 1, {fmt(alt['qv'], 4)}) gives "
        f"[{', '.join(fmt(k, 4) for k in alt['Kv'])}]; with that xdot gain K_D <= "
        f"{unstable_a[-1] if unstable_a else 'none'} is unstable (the report: unstable for small K_D)."
    )
    sec.notes = findings + [
        f"With our choice of k_xdot (the 4.2 value {fmt(kv, 4)}) the sweep stays comparable with 4.2-4.4, "
        f"but at K_P = 400 the slow pole sits at {fmt(m_p[i400]['re'], 3)} 1/s, so the 2000 N kick ends "
        f"{fmt(b['x'], 3)} m away and settles in {settled(b['ts'], b['t_end'])}, against the report's "
        "0.8-1 m and 6 s.",
        f"With the heavier k_xdot = {fmt(kv_alt, 4)}: K_D = "
        f"{', '.join(unstable_a) or 'none'} {'is' if len(unstable_a) == 1 else 'are'} unstable "
        f"(the report: 'unstable when K_D is small'; with k_xdot = {fmt(kv, 4)}: "
        f"{', '.join(unstable_d) or 'none'}), and K_D = 134 ends {fmt(a1['x'], 3)} m away after "
        f"{settled(a1['ts'], a1['t_end'])} (k_xdot {fmt(kv, 3)}: {fmt(x134, 3)} m). This suggests the "
        "report's 4.5 runs used a larger xdot gain than 4.2's, but the report does not print it.",
    ]
    sec.subsections = [p1, p2]
    return sec


def study_4_6(ctx: Context) -> Section:
    n = 9 if ctx.quick else 21
    I_vals = np.linspace(10.0, 50.0, n)
    l_vals = np.linspace(0.1, 0.5, n)

    def mesh(params):
        KP = np.zeros((n, n))
        KD = np.zeros((n, n))
        for a, I in enumerate(I_vals):
            for b, l in enumerate(l_vals):
                k = lqr_gain(params.replace(body_inertia=I, com_height=l))
                KP[a, b], KD[a, b] = -k[0], -k[1]
        return KP, KD

    KP, KD = mesh(ctx.params)
    KPf, KDf = mesh(ctx.params.replace(torque_per_amp=ctx.params.torque_per_amp / 2))
    fig = plt.figure(figsize=(11, 8.4))
    Ig, lg = np.meshgrid(I_vals, l_vals, indexing="ij")
    for j, (Z, name) in enumerate([(KP, "K_P = -K_phi"), (KD, "K_D = -K_phidot")]):
        ax = fig.add_subplot(2, 2, j + 1, projection="3d")
        ax.plot_surface(Ig, lg, Z, cmap="viridis", edgecolor="k", linewidth=0.2, alpha=0.9)
        ax.set_xlabel("inertia I (kg m^2)")
        ax.set_ylabel("COM distance l (m)")
        ax.set_zlabel(name)
        ax.set_title(f"{name} (LQR, Q = I, R = 1)")
        ax2 = fig.add_subplot(2, 2, j + 3)
        cs = ax2.contourf(Ig, lg, Z, levels=14, cmap="viridis")
        cl = ax2.contour(Ig, lg, Z, levels=7, colors="k", linewidths=0.6)
        ax2.clabel(cl, fmt="%.0f", fontsize=8)
        fig.colorbar(cs, ax=ax2, label=name)
        ax2.plot([ctx.params.body_inertia], [ctx.params.com_height], "r*", ms=12, label="nominal (I = 30, l = 0.25)")
        ax2.set_xlabel("inertia I (kg m^2)")
        ax2.set_ylabel("COM distance l (m)")
        ax2.legend(loc="upper left", fontsize=8)
    fig.suptitle("4.6 LQR gains as functions of body inertia I and COM distance l (Figure 11)")
    fig.tight_layout()
    name = "fig_4_6_gain_mesh.png"
    fig.savefig(ctx.path(name), dpi=DPI)
    plt.close(fig)

    def where(Z, fn):
        a, b = np.unravel_index(fn(Z), Z.shape)
        return f"I = {fmt(I_vals[a], 3)}, l = {fmt(l_vals[b], 3)}"

    dP_dI = np.mean(np.diff(KP, axis=0))
    dD_dI = np.mean(np.diff(KD, axis=0))
    dP_dl = np.mean(np.diff(KP, axis=1))
    dD_dl = np.mean(np.diff(KD, axis=1))
    ctx.key(
        f"4.6: over I 10-50, l 0.1-0.5: K_P {fmt(KP.min(), 3)}-{fmt(KP.max(), 3)}, K_D "
        f"{fmt(KD.min(), 3)}-{fmt(KD.max(), 3)} (the report: 360-460 and 50-380)."
    )
    sec = Section("4.6", "Effect of changing I and l on the control gains")
    sec.setup = (
        f"LQR (Q = I, R = 1) on the linearisation for I in {fmt(I_vals[0])}-{fmt(I_vals[-1])} "
        f"kg m^2 and l in {fmt(l_vals[0])}-{fmt(l_vals[-1])} m ({n} x {n} grid), other "
        "parameters nominal. The report does not give its ranges; these bracket the nominal "
        "I = 30, l = 0.25."
    )
    sec.figures = [
        (name, "K_P and K_D over (I, l): surfaces (top) and contour maps (bottom) (the report's Figure 11).")
    ]
    sec.report_says = [
        "The optimum gains decrease with increasing I and increase with increasing l.",
        "K_P stays between 360 and 460; K_D goes from 50 (high I, low l) to 380 (low I, high l).",
    ]
    sec.ours = [
        f"K_P ranges {fmt(KP.min(), 4)}-{fmt(KP.max(), 4)} (min at {where(KP, np.argmin)}, max at "
        f"{where(KP, np.argmax)}); it depends mainly on l (mean step per grid cell: "
        f"{fmt(dP_dl, 3)} along l, {fmt(dP_dI, 3)} along I).",
        f"K_D ranges {fmt(KD.min(), 4)}-{fmt(KD.max(), 4)} (min at {where(KD, np.argmin)}, max at "
        f"{where(KD, np.argmax)}); it depends mainly on I (mean step {fmt(dD_dI, 3)} along I, "
        f"{fmt(dD_dl, 3)} along l).",
        f"With K_f halved (one wheel, 0.85 N m/A): K_P {fmt(KPf.min(), 4)}-{fmt(KPf.max(), 4)}, K_D "
        f"{fmt(KDf.min(), 4)}-{fmt(KDf.max(), 4)}.",
    ]

    def trend(d):
        return "increases" if d > 0 else "decreases"

    report_p = (360.0, 460.0)
    overlap_p = max(0.0, min(KP.max(), report_p[1]) - max(KP.min(), report_p[0]))
    sec.notes = [
        f"Trends: here K_P {trend(dP_dl)} with l and {trend(dP_dI)} with I; K_D "
        f"{trend(dD_dI)} with I and, on average, {trend(dD_dl)} with l. The report has both gains "
        "decreasing with I and increasing with l, and K_D smallest at high I / low l and largest at "
        f"low I / high l; ours has K_D smallest at {where(KD, np.argmin)} and largest at "
        f"{where(KD, np.argmax)}.",
        f"Ranges: our K_P spans {fmt(KP.min(), 3)}-{fmt(KP.max(), 3)} "
        + (
            "(no overlap with the report's 360-460)"
            if overlap_p == 0
            else f"(overlapping the report's 360-460 over {fmt(overlap_p, 3)})"
        )
        + f"; our K_D spans {fmt(KD.min(), 3)}-{fmt(KD.max(), 3)} against the report's 50-380. "
        f"Halving K_f gives K_P {fmt(KPf.min(), 3)}-{fmt(KPf.max(), 3)} and K_D {fmt(KDf.min(), 3)}-"
        f"{fmt(KDf.max(), 3)}. Neither reproduces the report's mesh, whose model, weights and ranges "
        "the report does not state; its 400/134 'optimum' is not the Q = I gain either (4.5).",
    ]
    return sec
