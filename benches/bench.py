"""The speed benchmark: every way of stepping Krang, side by side, in one table.

Run it from a source checkout as ``python benches/bench.py`` (``krang-env bench`` only says so;
``--quick`` for a smoke test of a few seconds, ``--repeats R`` for more or fewer repeats,
``--no-cargo`` to skip the Rust ceiling). benches/README.md shows a run, the targets and what
the misses mean.

Every row is measured in the same process and run, interleaved: each repeat round measures
every row once, in a rotated order, and a row keeps its best round (the box this runs on is
usually shared and noisy; ratios matter, not absolute numbers). A row reports env-steps/s
(one env advanced one 2 ms control step), µs per call, and its fraction of the Rust ceiling
(``benches/ceiling.rs``: the same physics, ``krang_env::integrate::control_step``, with no
Python at all) at the same N and thread count.

Rows (:mod:`bench_rows`):

* the native vector env through the Gymnasium API (``gymnasium.make_vec("KrangBalance-v0")``,
  i.e. :class:`krang_env.envs.KrangBalanceVectorEnv`) at N = 1 … 65 536, one thread and all
  cores;
* Gymnasium's ``CartPoleVectorEnv`` and a NumPy-vectorised RK4 of the same Krang dynamics
  (checked against the Rust env to 1e-9) at the same N;
* ``SyncVectorEnv`` over ``KrangBalance-v0`` at N = 16;
* one env through ``gymnasium.make`` (µs per step) beside ``CartPole-v1``;
* the vector env's ``step`` with ``copy=False`` and a seeded ``reset`` of 65 536 envs;
* the vector env's ``step`` at N = 4096 with three RK4 substeps per period (the least a
  fractional latency costs), with each actuation option on, and all of them; with backlash,
  and with every option (actuation, backlash, sensors) on;
* ``krang_env._core.rollout`` at N = 4096;
* ``krang_env.simulate`` from an ordinary and from a subnormal state (the cost per step must
  not depend on the state's magnitude);
* the SB3 ``KrangVecEnv`` beside SB3's ``DummyVecEnv`` at 16 envs;
* the Rust ceiling; the memory that 65 536 envs add.

Then the design's targets, as measured ratios with PASS or MISS (:mod:`bench_report`). No
number here is ever asserted by a test: the tests run ``--quick`` only to check that the table
is produced.
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import sys
import time
from collections.abc import Sequence
from typing import Optional

import numpy as np

from bench_report import Report, Row, ceiling_rate_at, format_table, targets
from bench_rows import (
    AGREEMENT_STEPS,
    AGREEMENT_TOL,
    CEILING_STEPS,
    LABELS,
    MEMORY_N,
    Case,
    Options,
    actuation_cases,
    build_ceiling,
    cartpole_vector_cases,
    ceiling_command,
    measure_memory,
    mpc_cases,
    numpy_agreement,
    numpy_cases,
    rollout_cases,
    run_ceiling,
    sb3_cases,
    simulate_cases,
    single_cases,
    sync_case,
    vector_cases,
    vector_extra_cases,
)
from krang_env._core import MAX_NUM_THREADS
from krang_env.checks import check_count

#: Most measurement rounds, and most seconds a row is timed per round: far above the defaults,
#: and a run of the whole table at both still ends within hours.
MAX_REPEATS = 100
MAX_MIN_TIME = 10.0

#: Env counts of the scaling rows (full run, and --quick).
FULL_NS = (1, 16, 256, 4096, 65536)
QUICK_NS = (1, 16, 256, 4096)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python benches/bench.py",
        description="Speed of every way of stepping Krang, side by side, against the Rust ceiling.",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="smaller N and shorter timings: a smoke test of a few seconds (the first run also "
        "builds the Rust ceiling, about 80 s; --no-cargo skips it)",
    )
    p.add_argument(
        "--repeats", type=int, default=None, help="measurement rounds; each row keeps its best (default 5, --quick 1)"
    )
    p.add_argument(
        "--min-time",
        type=float,
        default=None,
        help="seconds each row is timed for per round (default 0.15, --quick 0.01)",
    )
    p.add_argument("--threads", type=int, default=None, help="the 'all cores' thread count (default os.cpu_count())")
    p.add_argument("--no-cargo", action="store_true", help="skip the Rust ceiling (no cargo build or run)")
    p.add_argument("--no-sb3", action="store_true", help="skip the Stable-Baselines3 rows (which import torch)")
    p.add_argument("--no-memory", action="store_true", help="skip the memory row (a subprocess)")
    return p


def parse_options(argv: Sequence[str]) -> Options:
    """The options of one run from its command line."""
    a = _parser().parse_args(list(argv))
    repeats = a.repeats if a.repeats is not None else (1 if a.quick else 5)
    min_time = a.min_time if a.min_time is not None else (0.01 if a.quick else 0.15)
    threads = a.threads if a.threads is not None else (os.cpu_count() or 1)
    check_count("--repeats", repeats, 1, MAX_REPEATS)
    check_count("--threads", threads, 1, MAX_NUM_THREADS)
    if not 0 < min_time <= MAX_MIN_TIME:
        raise ValueError(f"--min-time must be in (0, {MAX_MIN_TIME:g}] s, got {min_time}")
    return Options(
        quick=a.quick,
        repeats=repeats,
        min_time=min_time,
        threads=threads,
        cargo=not a.no_cargo,
        sb3=not a.no_sb3,
        memory=not a.no_memory,
        ns=QUICK_NS if a.quick else FULL_NS,
        rollout_steps=10 if a.quick else 250,
    )


def header(argv: Sequence[str]) -> str:
    import gymnasium

    import krang_env

    cpu = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), cpu)
    except OSError:
        pass
    versions = [f"python {platform.python_version()}", f"numpy {np.__version__}", f"gymnasium {gymnasium.__version__}"]
    try:
        from importlib.metadata import version

        versions.append(f"stable-baselines3 {version('stable-baselines3')}")
    except Exception:  # noqa: BLE001 - optional
        pass
    versions.append(f"krang-env {krang_env.__version__}")
    try:
        load = " load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())
    except OSError:
        load = ""
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return "\n".join(
        [
            "command: " + " ".join(shlex.quote(a) for a in ["python", "benches/bench.py", *argv]),
            f"machine: {platform.machine()} {cpu}; os.cpu_count() = {os.cpu_count()}, usable cores = {affinity};{load}",
            f"platform: {platform.platform()}",
            "versions: " + ", ".join(versions),
        ]
    )


def _progress(message: str) -> None:
    print(f"[bench] {message}", file=sys.stderr, flush=True)


def run(argv: Optional[Sequence[str]] = None) -> Report:
    """Measures everything, prints the header and the table, and returns the report."""
    argv = list(sys.argv[1:] if argv is None else argv)
    opts = parse_options(argv)
    started = time.perf_counter()
    print(header(argv), flush=True)
    report = Report()

    _progress("checking the NumPy implementation against the Rust env")
    agreement = numpy_agreement()
    report.notes.append(
        f"NumPy RK4 vs Rust env: max |Δstate| = {agreement:.1e} over {AGREEMENT_STEPS} steps of 64 envs "
        f"under currents of up to ±80 A (tolerance {AGREEMENT_TOL:g})"
    )
    if not agreement <= AGREEMENT_TOL:
        report.notes.append(
            "WARNING: the NumPy implementation disagrees with the Rust env: its rows are not comparable"
        )

    binary, why = (None, "--no-cargo")
    if opts.cargo:
        _progress(
            "building the Rust ceiling (cargo build --release --example ceiling; about 80 s on 2 cores "
            "the first time, seconds afterwards; --no-cargo skips it)"
        )
        binary, why = build_ceiling()
    ceiling_args = ceiling_command(opts)

    _progress("building the envs")
    cases: list[Case] = []
    vector, extra = vector_cases(opts)
    cases += vector
    cases += vector_extra_cases(opts)
    cases += actuation_cases(opts)
    cases += cartpole_vector_cases(opts)
    cases += numpy_cases(opts)
    cases.append(sync_case())
    cases += single_cases()
    cases += rollout_cases(opts)
    cases += mpc_cases(opts)
    cases += simulate_cases(opts)
    sb3_keys: set = set()
    if opts.sb3:
        sb3, sb3_notes = sb3_cases()
        cases += sb3
        sb3_keys = {c.key[0] for c in sb3}
        report.notes += sb3_notes
    else:
        report.notes.append("SB3 rows skipped (--no-sb3)")
    for threads in sorted({1, opts.threads}):
        if f"reset_seconds_{threads}" in extra:
            report.notes.append(
                f"setup: make_vec + reset(seed=0) of {max(opts.ns):,} envs ({threads} thread(s)) took "
                f"{extra[f'reset_seconds_{threads}']:.2f} s (untimed)"
            )

    _progress(f"calibrating {len(cases)} rows")
    for case in cases:
        case.calibrate(opts.min_time)

    ceiling: dict[tuple[int, int], dict] = {}
    for r in range(opts.repeats):
        _progress(f"round {r + 1}/{opts.repeats}")
        shift = r % len(cases)
        for case in cases[shift:] + cases[:shift]:
            case.measure()
        if binary is not None:
            for line in run_ceiling(binary, ceiling_args):
                key = (line["n"], line["threads"])
                if key not in ceiling or line["env_steps_per_s"] > ceiling[key]["env_steps_per_s"]:
                    ceiling[key] = line

    memory = None
    if opts.memory:
        _progress(f"measuring the memory of {MEMORY_N:,} envs in a subprocess")
        memory = measure_memory()

    by_key = {c.key: c for c in cases}
    for case in cases:
        rate = case.env_steps_per_call / case.best
        c = ceiling_rate_at(ceiling, case.n, case.threads)
        report.rows.append(
            Row(
                case.label,
                case.n,
                case.threads,
                rate,
                case.best * 1e6,
                None if c is None else rate / c,
                case.cpu_per_wall,
            )
        )
    if binary is None:
        report.rows.append(Row(LABELS["ceiling"], None, None, value=f"unavailable: {why}"))
    else:
        for (n, threads), line in sorted(ceiling.items(), key=lambda kv: (kv[0][1], kv[0][0])):
            rate = line["env_steps_per_s"]
            report.rows.append(Row(LABELS["ceiling"], n, threads, rate, 1e6 * n / rate, 1.0, line.get("cpu_per_wall")))
        report.notes.append(
            "ceiling: "
            + " ".join(
                shlex.quote(a) for a in ["cargo", "run", "--release", "--example", "ceiling", "--", *ceiling_args]
            )
            + f" (LQR feedback, {CEILING_STEPS}-step sweeps from tilted states; per round, best kept)"
        )
    if memory is not None:
        added = (memory["after"] - memory["before"]) / 1e6
        peak = (memory["peak_after"] - memory["peak_before"]) / 1e6
        report.rows.append(Row(LABELS["memory"], MEMORY_N, 1, value=f"{added:.1f} MB (peak +{peak:.1f} MB)"))
    report.rows.sort(key=lambda r: list(LABELS.values()).index(r.label))

    report.checks = targets(by_key, ceiling, memory, sb3_keys)
    if opts.quick:
        report.notes.append("--quick: short timings and N <= 4096; the numbers are a smoke test, not a measurement")
    report.notes.append(
        f"{opts.repeats} round(s), each row timed >= {opts.min_time:g} s per round, best round kept; "
        "vector/NumPy/SB3 actions: a fixed zero-current array (envs fall and autoreset); "
        "single envs: episode resets timed separately and subtracted; kicks off everywhere"
    )
    report.notes.append(
        "CPU/wall: process CPU time over wall time in a row's best round — about 1.0 for one "
        "thread and up to the thread count for more on an idle machine; well below that, other "
        "processes held the cores and the row (and its ratios) are pessimistic"
    )
    report.seconds = time.perf_counter() - started
    print(format_table(report), flush=True)
    return report


def main(argv: Optional[Sequence[str]] = None, prog: str = "python benches/bench.py") -> int:
    """Runs the benchmark and prints the table; returns 0 (misses are reported, not errors),
    or 2 for a bad argument (one line on stderr, ``prog: error: ...``)."""
    from krang_env.arguments import USER_ERRORS, user_error

    try:
        run(argv)
    except USER_ERRORS as err:
        return user_error(prog, err)
    return 0


if __name__ == "__main__":
    sys.exit(main())
