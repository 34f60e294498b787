"""Figures of a comparison (matplotlib, ``pip install "krang-env[plots]"``).

* :func:`plot_success`: success rate per scenario group and controller, with the 95 %
  bootstrap intervals;
* :func:`plot_robustness`: each controller's largest survivable kick against its largest
  recoverable initial tilt (every training seed a point);
* :func:`plot_frontier`: what each controller trades: its largest survivable kick against the
  largest phi noise it tolerates and against its cost on the nominal task;
* :func:`plot_kicks`: phi, x and the applied current over time for LQR and one member of each
  learned family under a 2000 N and a 9000 N kick with the 50 A limit.

Angles are drawn in degrees; everything computed stays in SI units.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any, Union

import numpy as np

from krang_env.evaluation.scenarios import get
from krang_env.studies.comparison.robustness import trajectory
from krang_env.studies.comparison.runner import Comparison, Controller, physical_limits
from krang_env.studies.comparison.stats import iqm

__all__ = ["plot_all", "plot_frontier", "plot_kicks", "plot_robustness", "plot_success"]

#: The kicks of :func:`plot_kicks`, N (the report's sections 4.2–4.3).
KICKS = (2000.0, 9000.0)


def _pyplot():
    try:
        import matplotlib
    except ImportError as exc:
        from krang_env.extras import install_hint

        raise ImportError(install_hint(exc, "plotting a comparison") or str(exc)) from None

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_success(comparison: Comparison, path: Union[str, os.PathLike]) -> None:
    """Grouped bars of the success rate per group, one bar per family, with intervals."""
    plt = _pyplot()
    families, groups = comparison.families, comparison.groups
    width = 0.8 / len(families)
    fig, ax = plt.subplots(figsize=(max(8.0, 1.3 * len(groups)) + 2.5, 4.2))
    x = np.arange(len(groups))
    for i, family in enumerate(families):
        estimates = [comparison.summary(family, g).success for g in groups]
        values = np.array([e.value for e in estimates])
        low = np.array([e.value - e.low for e in estimates])
        high = np.array([e.high - e.value for e in estimates])
        ax.bar(x + (i - (len(families) - 1) / 2) * width, values, width, yerr=[low, high], capsize=2, label=family)
    ax.set_xticks(x, groups, rotation=20, ha="right")
    ax.set_ylabel("success rate")
    ax.set_ylim(0, 1.05)
    ax.set_title(f"Episodes kept up, per scenario group ({comparison.episodes} episodes per scenario and member)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_robustness(comparison: Comparison, path: Union[str, os.PathLike]) -> None:
    """Largest kick (kN) against largest initial tilt (deg), a point per member."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for family in comparison.families:
        members = [c for c in comparison.members(family) if c.label in comparison.robustness]
        kicks = [comparison.robustness[c.label][0] / 1e3 for c in members]
        tilts = [math.degrees(comparison.robustness[c.label][1]) for c in members]
        ax.scatter(tilts, kicks, label=family, s=40, alpha=0.8)
    kick_limit, tilt_limit = physical_limits()
    ax.axhline(kick_limit / 1e3, color="k", ls="--", lw=1, label=f"physical limit ({kick_limit / 1e3:.1f} kN)")
    ax.axvline(math.degrees(tilt_limit), color="k", ls=":", lw=1, label=f"tilt limit ({math.degrees(tilt_limit):.1f}°)")
    ax.set_xlabel("largest recoverable initial tilt (deg)")
    ax.set_ylabel("largest kick survived from rest (kN, 0.1 s)")
    ax.set_title("What each controller survives, with the 50 A limit")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def nominal_cost(comparison: Comparison, label: str) -> float:
    """The IQM cost (x term out, as the tables cost) of member ``label`` over its episodes of
    the ``nominal`` scenario that stayed up; NaN without such episodes."""
    costs = [r.cost_no_x for r in comparison.runs if r.label == label and r.scenario == "nominal" and r.success]
    return float(iqm(costs)) if costs else math.nan


def plot_frontier(comparison: Comparison, path: Union[str, os.PathLike]) -> None:
    """Largest kick (kN) against the largest phi noise std tolerated (deg) and against the
    nominal cost, a point per member: up and right is more robust, up and left cheaper."""
    plt = _pyplot()
    fig, (noise_ax, cost_ax) = plt.subplots(1, 2, figsize=(11.0, 4.5), sharey=True)
    for family in comparison.families:
        members = [c for c in comparison.members(family) if c.label in comparison.robustness]
        kicks = [comparison.robustness[c.label][0] / 1e3 for c in members]
        noises = [math.degrees(comparison.robustness[c.label][2]) for c in members]
        costs = [nominal_cost(comparison, c.label) for c in members]
        noise_ax.scatter(noises, kicks, label=family, s=40, alpha=0.8)
        cost_ax.scatter(costs, kicks, label=family, s=40, alpha=0.8)
    kick_limit, _ = physical_limits()
    for ax in (noise_ax, cost_ax):
        ax.axhline(kick_limit / 1e3, color="k", ls="--", lw=1, label=f"physical limit ({kick_limit / 1e3:.1f} kN)")
    noise_ax.set_xlabel("largest phi noise kept up (deg std, 10 s from rest)")
    noise_ax.set_ylabel("largest kick survived from rest (kN, 0.1 s)")
    cost_ax.set_xlabel("nominal cost without the x term (IQM over the episodes kept up)")
    if not any(r.scenario == "nominal" for r in comparison.runs):
        cost_ax.text(0.5, 0.5, "no nominal runs in this comparison", ha="center", transform=cost_ax.transAxes)
    for ax in (noise_ax, cost_ax):
        ax.grid(alpha=0.3)
    noise_ax.legend(fontsize=8)
    fig.suptitle("What each controller trades, with the 50 A limit")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _one_per_family(controllers: Sequence[Controller]) -> list[Controller]:
    return list({c.family: c for c in reversed(controllers)}.values())[::-1]


def plot_kicks(controllers: Sequence[Controller], path: Union[str, os.PathLike], duration: float = 6.0) -> None:
    """phi (deg), x (m) and the applied current (A) for the first member of each family,
    under each kick of :data:`KICKS` over the first 0.1 s from rest, with the 50 A limit."""
    plt = _pyplot()
    overrides = dict(get("impulse_9000N_saturated").policy_overrides)
    fig, axes = plt.subplots(3, len(KICKS), figsize=(5.5 * len(KICKS), 7.5), sharex=True, squeeze=False)
    for j, force in enumerate(KICKS):
        for controller in _one_per_family(controllers):
            policy: Any = controller.policy
            if callable(getattr(policy, "with_overrides", None)):
                policy = policy.with_overrides(**overrides)
            run = trajectory(policy, (force, 0.0, 0.1), duration=duration)
            label = controller.label + (" (fell)" if run.fell else "")
            axes[0, j].plot(run.time, np.degrees(run.state[:, 0]), label=label, lw=1.2)
            axes[1, j].plot(run.time, run.state[:, 2], lw=1.2)
            axes[2, j].plot(run.time, run.current, lw=1.2)
        axes[0, j].set_title(f"{force:g} N for 0.1 s, 50 A limit")
        axes[2, j].set_xlabel("t (s)")
    for row, label in enumerate(("phi (deg)", "x (m)", "u (A)")):
        axes[row, 0].set_ylabel(label)
        for ax in axes[row]:
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_all(comparison: Comparison, out: Union[str, os.PathLike]) -> dict[str, str]:
    """The four figures into ``out`` (the robustness and frontier figures only with
    robustness results); returns their paths by kind."""
    os.makedirs(out, exist_ok=True)
    paths = {
        "success": os.path.join(out, "success.png"),
        "robustness": os.path.join(out, "robustness.png"),
        "frontier": os.path.join(out, "frontier.png"),
        "kicks": os.path.join(out, "kicks.png"),
    }
    plot_success(comparison, paths["success"])
    if comparison.robustness:
        plot_robustness(comparison, paths["robustness"])
        plot_frontier(comparison, paths["frontier"])
    else:
        del paths["robustness"], paths["frontier"]
    plot_kicks(comparison.controllers, paths["kicks"])
    return paths
