"""The speed benchmark of issue 4: every way of stepping Krang, side by side, in one table.

Run it as ``python -m krang_env.bench`` (``--quick`` for a smoke test of a few seconds,
``--repeats R`` for more or fewer repeats, ``--no-cargo`` to skip the Rust ceiling).

Every row is measured in the same process and run, interleaved: each repeat round measures
every row once, in a rotated order, and a row keeps its best round (the box this runs on is
usually shared and noisy; ratios matter, not absolute numbers). A row reports env-steps/s
(one env advanced one 2 ms control step), µs per call, and its fraction of the Rust ceiling
(``examples/ceiling.rs``: the same physics, ``krang_env::integrate::control_step``, with no
Python at all) at the same N and thread count.

Rows:

* the native vector env through the Gymnasium API (``gymnasium.make_vec("KrangBalance-v0")``,
  i.e. :class:`krang_env.envs.KrangBalanceVectorEnv`) at N = 1 … 65 536, one thread and all
  cores;
* Gymnasium's ``CartPoleVectorEnv`` and a NumPy-vectorised RK4 of the same Krang dynamics
  (written here, checked against the Rust env to 1e-9) at the same N;
* ``SyncVectorEnv`` over ``KrangBalance-v0`` at N = 16;
* one env through ``gymnasium.make`` (µs per step) beside ``CartPole-v1``;
* ``krang_env._core.rollout`` at N = 4096;
* the SB3 ``KrangVecEnv`` beside SB3's ``DummyVecEnv`` at 16 envs;
* the Rust ceiling; the memory that 65 536 envs add.

Then the targets of issue 4, as measured ratios with PASS or MISS. No number here is ever
asserted by a test: the tests run ``--quick`` only to check that the table is produced.
"""

from __future__ import annotations

import argparse
import gc
import inspect
import json
import math
import os
import platform
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

#: Env counts of the scaling rows (full run, and --quick).
FULL_NS = (1, 16, 256, 4096, 65536)
QUICK_NS = (1, 16, 256, 4096)

#: N of the targets that compare at one N, and of the rollout and SB3 rows.
TARGET_N = 4096
SB3_N = 16
MEMORY_N = 65536

#: `K` of `u = -K s`: `lqr(*linearize(), Q=I, R=1)` of the default plant (the same gain as
#: examples/ceiling.rs), used by the rollout rows.
LQR_GAIN = (-225.87148002, -70.53013683, -1.0, -7.8310029)

#: A row whose best round got less than this share of the cores it asked for (CPU/wall over
#: threads) ran on a busy machine: the checks that use it say so.
CONTENDED_SHARE = 0.85

#: Control periods per sweep of the ceiling binary (each sweep restarts from tilted states).
CEILING_STEPS = 16

#: The agreement the NumPy implementation must reach with the Rust env, absolute, per state
#: component, over AGREEMENT_STEPS steps.
AGREEMENT_TOL = 1e-9
AGREEMENT_STEPS = 5

LABELS = {
    "vector": "KrangBalanceVectorEnv.step (make_vec, Gymnasium API)",
    "cartpole_vector": "CartPoleVectorEnv.step (Gymnasium, NumPy)",
    "numpy": "NumPy RK4 of the same Krang dynamics",
    "sync": "SyncVectorEnv(KrangBalance-v0).step",
    "single": "KrangBalance-v0 single env step (gymnasium.make)",
    "cartpole_single": "CartPole-v1 single env step (gymnasium.make)",
    "rollout": "krang_env._core.rollout (LQR feedback)",
    "krang_vecenv": "KrangVecEnv.step (SB3)",
    "dummy_vecenv": "DummyVecEnv(KrangBalance-v0 x16).step (SB3)",
    "ceiling": "Rust ceiling (examples/ceiling.rs)",
    "memory": "memory added by 65,536 envs (RSS)",
}


# --------------------------------------------------------------------------------------------
# Options
# --------------------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m krang_env.bench",
        description="Speed of every way of stepping Krang, side by side, against the Rust ceiling (issue 4).",
    )
    p.add_argument("--quick", action="store_true", help="smaller N and shorter timings: a smoke test of a few seconds")
    p.add_argument("--repeats", type=int, default=None, help="measurement rounds; each row keeps its best (default 5, --quick 1)")
    p.add_argument("--min-time", type=float, default=None, help="seconds each row is timed for per round (default 0.15, --quick 0.01)")
    p.add_argument("--threads", type=int, default=None, help="the 'all cores' thread count (default os.cpu_count())")
    p.add_argument("--no-cargo", action="store_true", help="skip the Rust ceiling (no cargo build or run)")
    p.add_argument("--no-sb3", action="store_true", help="skip the Stable-Baselines3 rows (which import torch)")
    p.add_argument("--no-memory", action="store_true", help="skip the memory row (a subprocess)")
    return p


@dataclass
class Options:
    quick: bool
    repeats: int
    min_time: float
    threads: int
    cargo: bool
    sb3: bool
    memory: bool
    ns: tuple[int, ...]
    rollout_steps: int

    @classmethod
    def parse(cls, argv: Sequence[str]) -> "Options":
        a = _parser().parse_args(list(argv))
        repeats = a.repeats if a.repeats is not None else (1 if a.quick else 5)
        min_time = a.min_time if a.min_time is not None else (0.01 if a.quick else 0.15)
        threads = a.threads if a.threads is not None else (os.cpu_count() or 1)
        if repeats < 1 or not (min_time > 0) or threads < 1:
            raise SystemExit("--repeats and --threads must be >= 1 and --min-time > 0")
        return cls(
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


# --------------------------------------------------------------------------------------------
# Timed cases
# --------------------------------------------------------------------------------------------


@dataclass
class Case:
    """One row: `run(k)` makes k calls and returns the seconds they took (excluding anything
    the row's definition leaves out, e.g. single-env resets)."""

    key: tuple
    label: str
    n: int
    threads: int
    env_steps_per_call: int
    run: Callable[[int], float]
    calls: int = 0
    best: float = math.inf  # seconds per call
    cpu_per_wall: float = math.nan  # of the best round
    env: Any = None  # what `run` steps, kept alive

    def calibrate(self, min_time: float) -> None:
        self.run(1)  # warm-up (first-call allocations, caches, thread-pool start)
        k = 1
        while True:
            t = self.run(k)
            if t >= min_time / 4 or k >= 1 << 22:
                break
            k = max(2 * k, int(k * min_time / 4 / max(t, 1e-9)) + 1)
        self.calls = max(1, round(k * min_time / max(t, 1e-9)))

    def measure(self) -> None:
        gc.collect()
        wall, cpu = time.perf_counter(), time.process_time()
        t = self.run(self.calls)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        if t / self.calls < self.best:
            self.best = t / self.calls
            self.cpu_per_wall = cpu / wall if wall > 0 else math.nan


def _repeat(fn: Callable[[Any], Any], arg: Any) -> Callable[[int], float]:
    def run(k: int) -> float:
        start = time.perf_counter()
        for _ in range(k):
            fn(arg)
        return time.perf_counter() - start

    return run


# --------------------------------------------------------------------------------------------
# NumPy reference implementation of the Krang plant
# --------------------------------------------------------------------------------------------


class NumpyKrang:
    """What a Python user would write: eq. 19 (viscous friction, no external force) on arrays
    of shape (N,), classical RK4 with `substeps` steps per control period, the current held
    and saturated at ±`max_current`. Only the physics: no rewards, resets or observations."""

    def __init__(self, n: int, params=None, control_period: float = 0.002, substeps: int = 2, max_current: float = 50.0):
        from krang_env import KrangParams

        p = params if params is not None else KrangParams()
        if p.coulomb_kinetic != 0.0 or p.coulomb_static != 0.0:
            raise ValueError("NumpyKrang models viscous friction only")
        r = p.wheel_radius
        reflected = p.gear_ratio**2 * p.rotor_inertia
        self.r = r
        self.reflected = reflected
        self.A = p.body_mass * p.com_height**2 + p.body_inertia + reflected
        self.D = (p.body_mass + p.wheel_mass) * r + (p.wheel_inertia + reflected) / r
        self.mrl = p.body_mass * r * p.com_height
        self.mgl = p.body_mass * p.gravity * p.com_height
        self.kf = p.torque_per_amp
        self.b = p.viscous_friction
        self.h = control_period / substeps
        self.substeps = substeps
        self.max_current = max_current
        self.state = np.zeros((4, n))

    def derivative(self, phi, phidot, x, xdot, u):
        sin, cos = np.sin(phi), np.cos(phi)
        c = self.mrl * cos - self.reflected
        drive = self.kf * u
        friction = self.b * xdot
        wheel = drive + self.mrl * phidot * phidot * sin - friction
        body = -drive + self.mgl * sin + friction
        det = self.D * self.A - c * c / self.r
        phi_acc = (self.D * body - c / self.r * wheel) / det
        x_acc = (self.A * wheel - c * body) / det
        return phidot, phi_acc, xdot, x_acc

    def step(self, actions) -> np.ndarray:
        u = np.clip(np.asarray(actions, dtype=np.float64).reshape(-1), -self.max_current, self.max_current)
        s = tuple(self.state)
        h = self.h
        for _ in range(self.substeps):
            k1 = self.derivative(*s, u)
            k2 = self.derivative(*(si + 0.5 * h * ki for si, ki in zip(s, k1)), u)
            k3 = self.derivative(*(si + 0.5 * h * ki for si, ki in zip(s, k2)), u)
            k4 = self.derivative(*(si + h * ki for si, ki in zip(s, k3)), u)
            s = tuple(si + h / 6.0 * (a + 2.0 * b + 2.0 * c + d) for si, a, b, c, d in zip(s, k1, k2, k3, k4))
        self.state = np.stack(s)
        return self.state


def numpy_agreement(n: int = 64, steps: int = AGREEMENT_STEPS) -> float:
    """Max |NumPy − Rust| over `steps` steps of `n` envs under varied (some saturating)
    currents, per state component; the Rust side is the vector env's true `info["state"]`."""
    from krang_env.envs import KrangBalanceVectorEnv

    env = KrangBalanceVectorEnv(n, num_threads=1, kick_probability=0.0, initial_state_range=(0.3, 1.0, 0.5, 1.0))
    _, info = env.reset(seed=123)
    ref = NumpyKrang(n)
    ref.state = np.array(info["state"], dtype=np.float64).T.copy()
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(steps):
        actions = rng.uniform(-80.0, 80.0, size=(n, 1)).astype(np.float32)
        _, _, terminated, _, info = env.step(actions)
        ref.step(actions)
        if np.any(terminated):
            raise RuntimeError("an env fell during the agreement check")
        worst = max(worst, float(np.max(np.abs(ref.state.T - info["state"]))))
    return worst


# --------------------------------------------------------------------------------------------
# Case builders
# --------------------------------------------------------------------------------------------


def _vector_cases(opts: Options) -> tuple[list[Case], dict]:
    import gymnasium

    import krang_env  # noqa: F401  (registers the ids)

    cases, extra = [], {}
    for threads in sorted({1, opts.threads}):
        for n in opts.ns:
            start = time.perf_counter()
            env = gymnasium.make_vec("KrangBalance-v0", num_envs=n, num_threads=threads, kick_probability=0.0)
            env.reset(seed=0)
            if n == max(opts.ns):
                extra[f"reset_seconds_{threads}"] = time.perf_counter() - start
            actions = np.zeros((n, 1), dtype=np.float32)
            case = Case(("vector", n, threads), LABELS["vector"], n, threads, n, _repeat(env.step, actions))
            case.env = env  # keep alive
            cases.append(case)
    return cases, extra


def _cartpole_vector_cases(opts: Options) -> list[Case]:
    from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

    cases = []
    for n in opts.ns:
        env = CartPoleVectorEnv(num_envs=n)
        env.reset(seed=0)
        actions = np.ones(n, dtype=np.int64)
        case = Case(("cartpole_vector", n, 1), LABELS["cartpole_vector"], n, 1, n, _repeat(env.step, actions))
        case.env = env
        cases.append(case)
    return cases


def _numpy_cases(opts: Options) -> list[Case]:
    cases = []
    for n in opts.ns:
        sim = NumpyKrang(n)
        sim.state[0] = np.random.default_rng(0).uniform(-0.05, 0.05, n)
        actions = np.zeros((n, 1), dtype=np.float32)

        def run(k: int, sim=sim, actions=actions, start=sim.state.copy()) -> float:
            sim.state = start.copy()  # stay in the upright regime (falls would grow phi)
            t = time.perf_counter()
            for _ in range(k):
                sim.step(actions)
            return time.perf_counter() - t

        cases.append(Case(("numpy", n, 1), LABELS["numpy"], n, 1, n, run))
    return cases


def _sync_case() -> Case:
    import gymnasium

    env = gymnasium.make_vec("KrangBalance-v0", num_envs=SB3_N, vectorization_mode="sync", kick_probability=0.0)
    env.reset(seed=0)
    actions = np.zeros((SB3_N, 1), dtype=np.float32)
    case = Case(("sync", SB3_N, 1), LABELS["sync"], SB3_N, 1, SB3_N, _repeat(env.step, actions))
    case.env = env
    return case


def _single_run(env, actions: Sequence[Any]) -> Callable[[int], float]:
    """k steps of one env through its wrappers; resets at episode ends are timed separately
    and subtracted, so the row is the step alone (the same rule for Krang and CartPole)."""
    step, reset = env.step, env.reset
    m = len(actions)

    def run(k: int) -> float:
        reset_time = 0.0
        start = time.perf_counter()
        for i in range(k):
            _, _, terminated, truncated, _ = step(actions[i % m])
            if terminated or truncated:
                t = time.perf_counter()
                reset()
                reset_time += time.perf_counter() - t
        return time.perf_counter() - start - reset_time

    return run


def _single_cases() -> list[Case]:
    import gymnasium

    import krang_env  # noqa: F401

    krang = gymnasium.make("KrangBalance-v0", kick_probability=0.0)
    krang.reset(seed=0)
    cartpole = gymnasium.make("CartPole-v1")
    cartpole.reset(seed=0)
    # Valid actions, pre-made: zero current; CartPole alternates left and right (longer
    # episodes than a constant push).
    zero = np.zeros(1, dtype=np.float32)
    cases = [
        Case(("single", 1, 1), LABELS["single"], 1, 1, 1, _single_run(krang, [zero])),
        Case(("cartpole_single", 1, 1), LABELS["cartpole_single"], 1, 1, 1, _single_run(cartpole, [0, 1])),
    ]
    cases[0].env, cases[1].env = krang, cartpole
    return cases


def _rollout_cases(opts: Options) -> list[Case]:
    from krang_env._core import rollout
    from krang_env.envs.task import make_task_config

    config = make_task_config(kick_probability=0)
    n, steps = TARGET_N, opts.rollout_steps
    initial = np.zeros((n, 4))
    initial[:, 0] = np.random.default_rng(0).uniform(-0.05, 0.05, n)
    gains = np.array(LQR_GAIN)
    cases = []
    for threads in sorted({1, 2, opts.threads}):
        if threads > 1 and (os.cpu_count() or 1) < 2:
            continue

        def call(_, threads=threads):
            rollout(gains, initial, steps, config, record_every=steps, num_threads=threads)

        cases.append(Case(("rollout", n, threads), LABELS["rollout"], n, threads, n * steps, _repeat(call, None)))
    return cases


def _sb3_cases() -> tuple[list[Case], list[str]]:
    """KrangVecEnv and DummyVecEnv at 16 envs; rows that cannot be built carry a note."""
    notes: list[str] = []
    try:
        import gymnasium
        from stable_baselines3.common.vec_env import DummyVecEnv
    except ImportError as error:
        return [], [f"SB3 rows skipped: stable-baselines3 does not import ({error})"]
    import krang_env  # noqa: F401

    actions = np.zeros((SB3_N, 1), dtype=np.float32)
    cases = []
    try:
        from krang_env.sb3 import KrangVecEnv
    except ImportError as error:
        notes.append(f"KrangVecEnv row skipped: krang_env.sb3 does not import ({error})")
    else:
        params = inspect.signature(KrangVecEnv).parameters
        kwargs: dict[str, Any] = {}
        if "num_threads" in params:
            kwargs["num_threads"] = 1
        if "kick_probability" in params or any(p.kind is p.VAR_KEYWORD for p in params.values()):
            kwargs["kick_probability"] = 0.0
        args: list[Any] = [SB3_N]
        if "env_id" in params:
            args.append("KrangBalance-v0")
        vec = KrangVecEnv(*args, **kwargs)
        vec.seed(0)
        vec.reset()
        case = Case(("krang_vecenv", SB3_N, 1), LABELS["krang_vecenv"], SB3_N, 1, SB3_N, _repeat(vec.step, actions))
        case.env = vec
        cases.append(case)
    dummy = DummyVecEnv([lambda: gymnasium.make("KrangBalance-v0", kick_probability=0.0)] * SB3_N)
    dummy.seed(0)
    dummy.reset()
    case = Case(("dummy_vecenv", SB3_N, 1), LABELS["dummy_vecenv"], SB3_N, 1, SB3_N, _repeat(dummy.step, actions))
    case.env = dummy
    cases.append(case)
    return cases, notes


# --------------------------------------------------------------------------------------------
# The Rust ceiling and the memory row (subprocesses)
# --------------------------------------------------------------------------------------------


def repo_root() -> Optional[Path]:
    """The source checkout this package lives in (None for an installed wheel)."""
    root = Path(__file__).resolve().parent.parent
    return root if (root / "Cargo.toml").is_file() and (root / "examples" / "ceiling.rs").is_file() else None


def ceiling_command(opts: Options) -> list[str]:
    ns = ",".join(str(n) for n in opts.ns)
    threads = ",".join(str(t) for t in sorted({1, opts.threads}))
    return [
        "--n", ns, "--threads", threads, "--steps", str(CEILING_STEPS),
        "--min-time", f"{opts.min_time:g}", "--repeats", "1",
    ]


def build_ceiling() -> tuple[Optional[str], str]:
    """Builds examples/ceiling.rs (`cargo build --release --example ceiling`) and returns the
    binary's path, or None and why not."""
    root = repo_root()
    cargo = shutil.which("cargo")
    if root is None:
        return None, "no source checkout (Cargo.toml, examples/ceiling.rs) next to the package"
    if cargo is None:
        return None, "cargo is not on PATH"
    cmd = [cargo, "build", "--release", "--example", "ceiling", "--message-format=json-render-diagnostics"]
    try:
        done = subprocess.run(cmd, cwd=root, capture_output=True, text=True, timeout=900)
    except subprocess.TimeoutExpired:
        return None, "cargo build timed out"
    if done.returncode != 0:
        return None, f"cargo build failed: {done.stderr.strip().splitlines()[-1:] or done.returncode}"
    for line in done.stdout.splitlines():
        try:
            message = json.loads(line)
        except json.JSONDecodeError:
            continue
        if message.get("reason") == "compiler-artifact" and message.get("target", {}).get("name") == "ceiling":
            if message.get("executable"):
                return message["executable"], ""
    return None, "cargo build did not report the ceiling executable"


def run_ceiling(binary: str, args: list[str]) -> list[dict]:
    done = subprocess.run([binary, *args], capture_output=True, text=True, timeout=600, check=True)
    return [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]


_MEMORY_SCRIPT = r"""
import gc, json, os, resource, sys
import numpy as np
import gymnasium
import krang_env
from krang_env.envs import KrangBalanceVectorEnv

n, steps = int(sys.argv[1]), int(sys.argv[2])
page = os.sysconf("SC_PAGE_SIZE")

def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * page

def peak():
    # VmHWM, not getrusage's ru_maxrss: the latter survives exec, so it would start at the
    # (large) RSS of the benchmark process that forked this one.
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

actions = np.zeros((n, 1), dtype=np.float32)
gc.collect()
before, peak_before = rss(), peak()
env = KrangBalanceVectorEnv(n, num_threads=1, kick_probability=0.0)
constructed = rss()
out = env.reset(seed=0)
for _ in range(steps):
    out = env.step(actions)
gc.collect()
after = rss()
print(json.dumps({"before": before, "constructed": constructed, "after": after,
                  "peak_before": peak_before, "peak_after": peak()}))
"""


def measure_memory(n: int = MEMORY_N, steps: int = 10) -> dict:
    """RSS of a fresh interpreter before and after building, resetting and stepping
    `n` envs (bytes), measured in a subprocess so that nothing else here counts."""
    done = subprocess.run(
        [sys.executable, "-c", _MEMORY_SCRIPT, str(n), str(steps)],
        capture_output=True, text=True, timeout=300, check=True,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


# --------------------------------------------------------------------------------------------
# The report
# --------------------------------------------------------------------------------------------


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
        load = " load average %.2f %.2f %.2f" % os.getloadavg()
    except OSError:
        load = ""
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return "\n".join(
        [
            "command: " + " ".join(shlex.quote(a) for a in [sys.executable, "-m", "krang_env.bench", *argv]),
            f"machine: {platform.machine()} {cpu}; os.cpu_count() = {os.cpu_count()}, usable cores = {affinity};{load}",
            f"platform: {platform.platform()}",
            "versions: " + ", ".join(versions),
        ]
    )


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


def _progress(message: str) -> None:
    print(f"[bench] {message}", file=sys.stderr, flush=True)


def run(argv: Optional[Sequence[str]] = None) -> Report:
    """Measures everything, prints the header and the table, and returns the report."""
    argv = list(sys.argv[1:] if argv is None else argv)
    opts = Options.parse(argv)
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
        report.notes.append("WARNING: the NumPy implementation disagrees with the Rust env: its rows are not comparable")

    binary, why = (None, "--no-cargo")
    if opts.cargo:
        _progress("building examples/ceiling.rs (cargo build --release --example ceiling)")
        binary, why = build_ceiling()
    ceiling_args = ceiling_command(opts)

    _progress("building the envs")
    cases: list[Case] = []
    vector, extra = _vector_cases(opts)
    cases += vector
    cases += _cartpole_vector_cases(opts)
    cases += _numpy_cases(opts)
    cases.append(_sync_case())
    cases += _single_cases()
    cases += _rollout_cases(opts)
    sb3_keys: set = set()
    if opts.sb3:
        sb3, sb3_notes = _sb3_cases()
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

    # ---- rows ---------------------------------------------------------------------------
    def ceiling_rate(n: int, threads: int) -> Optional[float]:
        line = ceiling.get((n, threads))
        return None if line is None else line["env_steps_per_s"]

    by_key = {c.key: c for c in cases}
    for case in cases:
        rate = case.env_steps_per_call / case.best
        c = ceiling_rate(case.n, case.threads)
        report.rows.append(
            Row(case.label, case.n, case.threads, rate, case.best * 1e6, None if c is None else rate / c, case.cpu_per_wall)
        )
    if binary is None:
        report.rows.append(Row(LABELS["ceiling"], None, None, value=f"unavailable: {why}"))
    else:
        for (n, threads), line in sorted(ceiling.items(), key=lambda kv: (kv[0][1], kv[0][0])):
            rate = line["env_steps_per_s"]
            report.rows.append(Row(LABELS["ceiling"], n, threads, rate, 1e6 * n / rate, 1.0, line.get("cpu_per_wall")))
        report.notes.append(
            "ceiling: " + " ".join(shlex.quote(a) for a in ["cargo", "run", "--release", "--example", "ceiling", "--", *ceiling_args])
            + f" (LQR feedback, {CEILING_STEPS}-step sweeps from tilted states; per round, best kept)"
        )
    if memory is not None:
        added = (memory["after"] - memory["before"]) / 1e6
        peak = (memory["peak_after"] - memory["peak_before"]) / 1e6
        report.rows.append(
            Row(LABELS["memory"], MEMORY_N, 1, value=f"{added:.1f} MB (peak +{peak:.1f} MB)")
        )
    report.rows.sort(key=lambda r: list(LABELS.values()).index(r.label))

    # ---- targets ------------------------------------------------------------------------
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
        return (f"(unreliable: CPU/wall {worst[1]:.2f} with {worst[2]} thread(s) — other processes "
                "held the cores; rerun when the machine is idle)")

    sb3_missing = "" if "krang_vecenv" in sb3_keys else "(KrangVecEnv unavailable)"
    report.checks = [
        Check(f"vector env N={n}, 1 thread / Rust ceiling (1 thread, N={n})",
              ratio(rate(("vector", n, 1)), ceiling_rate(n, 1)), 0.8, True,
              busy(("vector", n, 1), ("ceiling", n, 1))),
        Check(f"vector env N={n}, 1 thread / NumPy RK4 (N={n})",
              ratio(rate(("vector", n, 1)), rate(("numpy", n, 1))), 3.0, True,
              busy(("vector", n, 1), ("numpy", n, 1))),
        Check("vector env N=1 per call / CartPoleVectorEnv N=1 per call",
              ratio(per_call(("vector", 1, 1)), per_call(("cartpole_vector", 1, 1))), 0.2, False,
              busy(("vector", 1, 1), ("cartpole_vector", 1, 1))),
        Check("KrangBalance-v0 step / CartPole-v1 step (gymnasium.make)",
              ratio(per_call(("single", 1, 1)), per_call(("cartpole_single", 1, 1))), 0.7, False,
              busy(("single", 1, 1), ("cartpole_single", 1, 1))),
        Check(f"rollout N={n}, 1 thread / Rust ceiling (1 thread, N={n})",
              ratio(rate(("rollout", n, 1)), ceiling_rate(n, 1)), 0.9, True,
              busy(("rollout", n, 1), ("ceiling", n, 1))),
        Check(f"rollout N={n}, 2 threads / rollout 1 thread",
              None if two is None else ratio(rate(("rollout", n, 2)), rate(("rollout", n, 1))), 1.7, True,
              busy(("rollout", n, 2), ("rollout", n, 1)) if two is not None else "(fewer than 2 cores)"),
        Check(f"KrangVecEnv / DummyVecEnv cost per env-step ({SB3_N} envs)",
              ratio(per_call(("krang_vecenv", SB3_N, 1)), per_call(("dummy_vecenv", SB3_N, 1))), 0.2, False,
              sb3_missing or busy(("krang_vecenv", SB3_N, 1), ("dummy_vecenv", SB3_N, 1))),
        Check(f"memory added by {MEMORY_N:,} envs, MB",
              None if memory is None else (memory["after"] - memory["before"]) / 1e6, 64.0, False),
    ]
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


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Runs the benchmark and prints the table; returns 0 (misses are reported, not errors)."""
    run(argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
