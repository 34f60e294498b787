"""The benchmark's printed report: its rows, the design's targets with a PASS or MISS
verdict each, and the table (the verdicts of past runs are discussed in benches/README.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

from bench_rows import MEMORY_N, SB3_N, TARGET_N, Case

#: A row whose best round got less than this share of the cores it asked for (CPU/wall over
#: threads) ran on a busy machine: the checks that use it say so.
CONTENDED_SHARE = 0.85


@dataclass
class Row:
    """One printed row. `rate` in env-steps/s, `us_per_call` in µs, `fraction` of the ceiling."""

    label: str
    n: Optional[int]
    threads: Optional[int]
    rate: Optional[float] = None
    us_per_call: Optional[float] = None
    fraction: Optional[float] = None
    cpu_per_wall: Optional[float] = None
    value: Optional[str] = None  # free text for rows that are not rates (memory, unavailable)


@dataclass
class Check:
    name: str
    measured: Optional[float]
    target: float
    at_least: bool  # measured >= target passes (else measured <= target passes)
    detail: str = ""

    @property
    def status(self) -> str:
        if self.measured is None or not math.isfinite(self.measured):
            return "N/A"
        ok = self.measured >= self.target if self.at_least else self.measured <= self.target
        return "PASS" if ok else "MISS"

    @property
    def margin(self) -> str:
        if self.status == "N/A":
            return ""
        # How far the measurement is past (+) or short of (−) the target, as a fraction of it.
        ratio = self.measured / self.target if self.at_least else self.target / self.measured
        return f"{(ratio - 1.0) * 100:+.0f}%"


@dataclass
class Report:
    rows: list[Row] = field(default_factory=list)
    checks: list[Check] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0


def ceiling_rate_at(ceiling: dict[tuple[int, int], dict], n: int, threads: int) -> Optional[float]:
    """The Rust ceiling's env-steps/s at ``n`` envs and ``threads`` threads, if measured."""
    line = ceiling.get((n, threads))
    return None if line is None else line["env_steps_per_s"]


def targets(
    by_key: dict[tuple, Case], ceiling: dict[tuple[int, int], dict], memory: Optional[dict], sb3_keys: set
) -> list[Check]:
    """The design's targets as ratios of the measured rows, each with its verdict.

    Args:
        by_key: the timed rows by key (``("vector", N, threads)``, ...).
        ceiling: the Rust ceiling's best line per ``(N, threads)``.
        memory: what :func:`bench_rows.measure_memory` returned, or ``None``.
        sb3_keys: the SB3 rows that could be built.
    """

    def ceiling_rate(n: int, threads: int) -> Optional[float]:
        return ceiling_rate_at(ceiling, n, threads)

    def rate(key) -> Optional[float]:
        case = by_key.get(key)
        return None if case is None else case.env_steps_per_call / case.best

    def per_call(key) -> Optional[float]:
        case = by_key.get(key)
        return None if case is None else case.best

    def ratio(a, b) -> Optional[float]:
        return None if a is None or b is None else a / b

    n = TARGET_N
    two = 2 if ("rollout", n, 2) in by_key else None

    def busy(*keys) -> str:
        """A warning when a row behind a check ran with fewer cores than it asked for."""
        worst = None
        for key in keys:
            if key[0] == "ceiling":
                line = ceiling.get(key[1:])
                cpu = None if line is None else line.get("cpu_per_wall")
            else:
                case = by_key.get(key)
                cpu = None if case is None else case.cpu_per_wall
            if cpu is None or not math.isfinite(cpu):
                continue
            share = cpu / key[2]
            if share < CONTENDED_SHARE and (worst is None or share < worst[0]):
                worst = (share, cpu, key[2])
        if worst is None:
            return ""
        return (
            f"(unreliable: CPU/wall {worst[1]:.2f} with {worst[2]} thread(s) — other processes "
            "held the cores; rerun when the machine is idle)"
        )

    def substep_floor() -> str:
        """What the fractional latency's third RK4 substep alone costs, beside the check."""
        floor = ratio(per_call(("three_substeps", n, 1)), per_call(("vector", n, 1)))
        return "" if floor is None else f"(the three-substep row, the least a fractional latency costs: {floor:.2f})"

    sb3_missing = "" if "krang_vecenv" in sb3_keys else "(KrangVecEnv unavailable)"
    return [
        Check(
            f"vector env N={n}, 1 thread / Rust ceiling (1 thread, N={n})",
            ratio(rate(("vector", n, 1)), ceiling_rate(n, 1)),
            0.8,
            True,
            busy(("vector", n, 1), ("ceiling", n, 1)),
        ),
        Check(
            f"vector env N={n}, 1 thread / CartPoleVectorEnv (N={n})",
            ratio(rate(("vector", n, 1)), rate(("cartpole_vector", n, 1))),
            1.1,
            True,
            busy(("vector", n, 1), ("cartpole_vector", n, 1)),
        ),
        Check(
            f"vector env N={n}, 1 thread, copy=False / Rust ceiling (1 thread, N={n})",
            ratio(rate(("vector_nocopy", n, 1)), ceiling_rate(n, 1)),
            0.8,
            True,
            busy(("vector_nocopy", n, 1), ("ceiling", n, 1)),
        ),
        Check(
            f"vector env N={n}, 1 thread / NumPy RK4 (N={n})",
            ratio(rate(("vector", n, 1)), rate(("numpy", n, 1))),
            3.0,
            True,
            busy(("vector", n, 1), ("numpy", n, 1)),
        ),
        Check(
            "vector env N=1 per call / CartPoleVectorEnv N=1 per call",
            ratio(per_call(("vector", 1, 1)), per_call(("cartpole_vector", 1, 1))),
            0.2,
            False,
            busy(("vector", 1, 1), ("cartpole_vector", 1, 1)),
        ),
        Check(
            "KrangBalance-v0 step / CartPole-v1 step (gymnasium.make)",
            ratio(per_call(("single", 1, 1)), per_call(("cartpole_single", 1, 1))),
            0.7,
            False,
            busy(("single", 1, 1), ("cartpole_single", 1, 1)),
        ),
        Check(
            f"rollout N={n}, 1 thread / Rust ceiling (1 thread, N={n})",
            ratio(rate(("rollout", n, 1)), ceiling_rate(n, 1)),
            0.9,
            True,
            busy(("rollout", n, 1), ("ceiling", n, 1)),
        ),
        Check(
            f"rollout N={n}, 2 threads / rollout 1 thread",
            None if two is None else ratio(rate(("rollout", n, 2)), rate(("rollout", n, 1))),
            1.8,
            True,
            busy(("rollout", n, 2), ("rollout", n, 1)) if two is not None else "(fewer than 2 cores)",
        ),
        Check(
            f"KrangVecEnv / DummyVecEnv cost per env-step ({SB3_N} envs)",
            ratio(per_call(("krang_vecenv", SB3_N, 1)), per_call(("dummy_vecenv", SB3_N, 1))),
            0.2,
            False,
            sb3_missing or busy(("krang_vecenv", SB3_N, 1), ("dummy_vecenv", SB3_N, 1)),
        ),
        Check(
            f"vector env N={n}, 1 thread, every actuation option / plain step, per call",
            ratio(per_call(("act_all", n, 1)), per_call(("vector", n, 1))),
            1.3,
            False,
            busy(("act_all", n, 1), ("vector", n, 1)) or substep_floor(),
        ),
        Check(
            f"seeded reset of {MEMORY_N:,} envs / one step at that N (1 thread), in steps",
            ratio(per_call(("reset", MEMORY_N, 1)), per_call(("vector", MEMORY_N, 1))),
            10.0,
            False,
            busy(("reset", MEMORY_N, 1), ("vector", MEMORY_N, 1)),
        ),
        Check(
            "simulate per step: from 1e-310 rad / from 0.05 rad (flat: no subnormal cliff)",
            ratio(per_call(("simulate_tiny", 1, 1)), per_call(("simulate", 1, 1))),
            1.5,
            False,
            busy(("simulate_tiny", 1, 1), ("simulate", 1, 1)),
        ),
        Check(
            f"memory added by {MEMORY_N:,} envs, MB",
            None if memory is None else (memory["after"] - memory["before"]) / 1e6,
            64.0,
            False,
        ),
    ]


def _fmt_rate(rate: Optional[float]) -> str:
    return "" if rate is None else f"{rate:,.0f}"


def _fmt_us(us: Optional[float]) -> str:
    if us is None:
        return ""
    return f"{us:,.1f}" if us >= 100 else f"{us:.2f}"


def format_table(report: Report) -> str:
    head = ("row", "N", "threads", "env-steps/s", "µs/call", "× ceiling", "CPU/wall")
    lines = []
    for r in report.rows:
        if r.value is not None:
            lines.append((r.label, str(r.n or ""), str(r.threads or ""), r.value, "", "", ""))
        else:
            frac = "" if r.fraction is None else f"{r.fraction:.3f}"
            cpu = "" if r.cpu_per_wall is None or not math.isfinite(r.cpu_per_wall) else f"{r.cpu_per_wall:.2f}"
            lines.append((r.label, str(r.n), str(r.threads), _fmt_rate(r.rate), _fmt_us(r.us_per_call), frac, cpu))
    widths = [max(len(h), *(len(line[i]) for line in lines)) for i, h in enumerate(head)]

    def fmt(cols):
        return "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(cols, widths)))

    rule = "-" * len(fmt(head))
    out = [rule, fmt(head), rule, *(fmt(line) for line in lines), rule, "targets:"]
    for c in report.checks:
        sign = ">=" if c.at_least else "<="
        measured = "n/a" if c.measured is None else f"{c.measured:.3f}"
        out.append(f"  {c.status:4}  {c.name}: {measured} (target {sign} {c.target:g}) {c.margin}  {c.detail}".rstrip())
    if report.notes:
        out.append("notes:")
        out.extend(f"  - {note}" for note in report.notes)
    out.append(f"total time: {report.seconds:.1f} s")
    return "\n".join(out)
