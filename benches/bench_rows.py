"""What the benchmark measures: one timed :class:`Case` per row (the native envs, Gymnasium's
CartPole, a NumPy RK4 of the same dynamics, SB3), the Rust ceiling (``benches/ceiling.rs``,
built and run by cargo) and the memory row (a subprocess)."""

from __future__ import annotations

import gc
import inspect
import json
import math
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import numpy as np

#: N of the targets that compare at one N, and of the rollout and SB3 rows.
TARGET_N = 4096
SB3_N = 16
MEMORY_N = 65536

#: `K` of `u = -K s`: `lqr(*linearize(), Q=I, R=1)` of the default plant (the same gain as
#: benches/ceiling.rs), used by the rollout rows.
LQR_GAIN = (-225.87148002, -70.53013683, -1.0, -7.8310029)

#: Control periods per sweep of the ceiling binary (each sweep restarts from tilted states).
CEILING_STEPS = 16

#: The agreement the NumPy implementation must reach with the Rust env, absolute, per state
#: component, over AGREEMENT_STEPS steps.
AGREEMENT_TOL = 1e-9
AGREEMENT_STEPS = 5

LABELS = {
    "vector": "KrangBalanceVectorEnv.step (make_vec, Gymnasium API)",
    "vector_nocopy": "KrangBalanceVectorEnv.step, copy=False (make_vec)",
    "reset": "KrangBalanceVectorEnv.reset(seed=0) (make_vec)",
    "three_substeps": "KrangBalanceVectorEnv.step, max_substep=2/3 ms (3 RK4 substeps)",
    "act_delay": "KrangBalanceVectorEnv.step, action_delay=2",
    "act_fraction": "KrangBalanceVectorEnv.step, action_delay=1.5",
    "act_lag": "KrangBalanceVectorEnv.step, current_time_constant=0.3 ms",
    "act_voltage": "KrangBalanceVectorEnv.step, supply_voltage=24 V",
    "act_all": "KrangBalanceVectorEnv.step, every actuation option",
    "backlash": "KrangBalanceVectorEnv.step, backlash=0.01 rad",
    "every_option": "KrangBalanceVectorEnv.step, every actuation option, backlash and sensor",
    "cartpole_vector": "CartPoleVectorEnv.step (Gymnasium, NumPy)",
    "numpy": "NumPy RK4 of the same Krang dynamics",
    "sync": "SyncVectorEnv(KrangBalance-v0).step",
    "single": "KrangBalance-v0 single env step (gymnasium.make)",
    "cartpole_single": "CartPole-v1 single env step (gymnasium.make)",
    "rollout": "krang_env._core.rollout (LQR feedback)",
    "mpc_free": "MPC.control, no constraint active (dlqr shortcut)",
    "mpc_active": "MPC.control, current limit active (Clarabel QP)",
    "simulate": "krang_env.simulate (LQR, 20 s from 0.05 rad)",
    "simulate_tiny": "krang_env.simulate (LQR, 20 s from 1e-310 rad)",
    "krang_vecenv": "KrangVecEnv.step (SB3)",
    "dummy_vecenv": "DummyVecEnv(KrangBalance-v0 x16).step (SB3)",
    "ceiling": "Rust ceiling (benches/ceiling.rs)",
    "memory": "memory added by 65,536 envs (RSS)",
}


@dataclass
class Options:
    """What one run measures (see ``python benches/bench.py --help``)."""

    quick: bool
    repeats: int
    min_time: float
    threads: int
    cargo: bool
    sb3: bool
    memory: bool
    ns: tuple[int, ...]
    rollout_steps: int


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


class NumpyKrang:
    """What a Python user would write: eq. 19 (viscous friction, no external force) on arrays
    of shape (N,), classical RK4 with `substeps` steps per control period, the current held
    and saturated at ±`max_current`. Only the physics: no rewards, resets or observations."""

    def __init__(
        self, n: int, params=None, control_period: float = 0.002, substeps: int = 2, max_current: float = 50.0
    ):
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


def vector_cases(opts: Options) -> tuple[list[Case], dict]:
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


def vector_extra_cases(opts: Options) -> list[Case]:
    """`step` with `copy=False` (persistent output arrays) at the target N and the largest N,
    and a seeded `reset` of every env at the largest N (one thread)."""
    import gymnasium

    import krang_env  # noqa: F401  (registers the ids)

    cases = []
    for n in sorted({TARGET_N, max(opts.ns)}):
        env = gymnasium.make_vec("KrangBalance-v0", num_envs=n, num_threads=1, kick_probability=0.0, copy=False)
        env.reset(seed=0)
        actions = np.zeros((n, 1), dtype=np.float32)
        case = Case(("vector_nocopy", n, 1), LABELS["vector_nocopy"], n, 1, n, _repeat(env.step, actions))
        case.env = env
        cases.append(case)
    n = max(opts.ns)
    env = gymnasium.make_vec("KrangBalance-v0", num_envs=n, num_threads=1, kick_probability=0.0)

    def reset(_, env=env):
        env.reset(seed=0)

    # env-steps per call: none; the row is read as µs per call against the step's.
    case = Case(("reset", n, 1), LABELS["reset"], n, 1, n, _repeat(reset, None))
    case.env = env
    cases.append(case)
    return cases


#: The actuation rows' task arguments, each option on alone and all of them (the latency and
#: the bus drawn per episode), at the assumed values of docs/actuation.md; then the gear's
#: backlash alone and every option of the drive, the gear and the sensors together. First the
#: plain task integrated in three RK4 substeps per period instead of two: a fractional latency
#: moves the command's edge inside a 1 ms substep and so splits it, which makes this row the
#: least that any task with one can cost.
ACTUATION_TASKS = {
    "three_substeps": {"max_substep": 0.002 / 3},
    "act_delay": {"action_delay": 2.0},
    "act_fraction": {"action_delay": 1.5},
    "act_lag": {"current_time_constant": 3e-4},
    "act_voltage": {"supply_voltage": 24.0},
    "act_all": {"action_delay_range": (0.0, 3.0), "current_time_constant": 3e-4, "supply_voltage_range": (20.0, 24.0)},
    "backlash": {"backlash": 0.01},
    "every_option": {
        "action_delay_range": (0.0, 3.0),
        "current_time_constant": 3e-4,
        "supply_voltage_range": (20.0, 24.0),
        "backlash_range": (0.005, 0.02),
        "sensor_period": 2,
        "sensor_encoder_cpr": 4096,
        "sensor_tilt_tau": 0.5,
        "sensor_gyro_noise": 1e-3,
        "sensor_gyro_bias_walk": 1e-4,
        "sensor_accel_noise": 1e-3,
    },
}


def actuation_cases(opts: Options) -> list[Case]:
    """The vector env's `step` at the target N (one thread) with each actuation option on,
    backlash, and every option together, to set beside the plain step's row."""
    import gymnasium

    import krang_env  # noqa: F401  (registers the ids)

    cases = []
    n = TARGET_N
    for key, task in ACTUATION_TASKS.items():
        env = gymnasium.make_vec("KrangBalance-v0", num_envs=n, num_threads=1, kick_probability=0.0, **task)
        env.reset(seed=0)
        actions = np.zeros((n, 1), dtype=np.float32)
        case = Case((key, n, 1), LABELS[key], n, 1, n, _repeat(env.step, actions))
        case.env = env
        cases.append(case)
    return cases


def simulate_cases(opts: Options) -> list[Case]:
    """One 20 s closed-loop `simulate` from an ordinary tilt and from a subnormal one: the
    cost per step must not depend on the state's magnitude."""
    import krang_env

    steps = 500 if opts.quick else 10_000
    cases = []
    for key, tilt in (("simulate", 0.05), ("simulate_tiny", 1e-310)):

        def call(_, tilt=tilt):
            krang_env.simulate([tilt, 0.0, 0.0, 0.0], steps * 0.002, gains=LQR_GAIN)

        cases.append(Case((key, 1, 1), LABELS[key], 1, 1, steps, _repeat(call, None)))
    return cases


def cartpole_vector_cases(opts: Options) -> list[Case]:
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


def numpy_cases(opts: Options) -> list[Case]:
    cases = []
    for n in opts.ns:
        sim = NumpyKrang(n)
        sim.state[0] = np.random.default_rng(0).uniform(-0.05, 0.05, n)
        actions = np.zeros((n, 1), dtype=np.float32)
        start = sim.state.copy()

        def run(k: int, sim=sim, actions=actions, start=start) -> float:
            sim.state = start.copy()  # stay in the upright regime (falls would grow phi)
            t = time.perf_counter()
            for _ in range(k):
                sim.step(actions)
            return time.perf_counter() - t

        cases.append(Case(("numpy", n, 1), LABELS["numpy"], n, 1, n, run))
    return cases


def sync_case() -> Case:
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


def single_cases() -> list[Case]:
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


def rollout_cases(opts: Options) -> list[Case]:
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


#: States per MPC call: the unconstrained shortcut is cheap enough for the target N; a QP
#: per state is not, and its cost per state does not depend on N.
MPC_N = {"mpc_free": TARGET_N, "mpc_active": 64}


def mpc_cases(opts: Options) -> list[Case]:
    """The MPC reference's cost per env-step (one state's current), where no constraint is
    active (small tilts: the dlqr shortcut) and where the limit binds (tilts of 0.15-0.3 rad,
    where LQR asks for 60-120 A: one QP each), on one thread and on `opts.threads`."""
    from krang_env._core import MPC

    rng = np.random.default_rng(0)
    states = {
        "mpc_free": np.column_stack([rng.uniform(-0.02, 0.02, MPC_N["mpc_free"]), np.zeros((MPC_N["mpc_free"], 3))]),
        "mpc_active": np.column_stack(
            [
                rng.choice([-1, 1], MPC_N["mpc_active"]) * rng.uniform(0.15, 0.3, MPC_N["mpc_active"]),
                np.zeros((MPC_N["mpc_active"], 3)),
            ]
        ),
    }
    cases = []
    for threads in sorted({1, opts.threads}):
        mpc = MPC(num_threads=threads)
        for key, batch in states.items():
            n = len(batch)
            cases.append(Case((key, n, threads), LABELS[key], n, threads, n, _repeat(mpc.control, batch), env=mpc))
    return cases


def sb3_cases() -> tuple[list[Case], list[str]]:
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
        from krang_env.integrations.sb3 import KrangVecEnv
    except ImportError as error:
        notes.append(f"KrangVecEnv row skipped: krang_env.integrations.sb3 does not import ({error})")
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


def repo_root() -> Path:
    """The source checkout this benchmark lives in (benches/ is one level below it)."""
    return Path(__file__).resolve().parent.parent


def ceiling_command(opts: Options) -> list[str]:
    ns = ",".join(str(n) for n in opts.ns)
    threads = ",".join(str(t) for t in sorted({1, opts.threads}))
    return [
        "--n",
        ns,
        "--threads",
        threads,
        "--steps",
        str(CEILING_STEPS),
        "--min-time",
        f"{opts.min_time:g}",
        "--repeats",
        "1",
    ]


def build_ceiling() -> tuple[Optional[str], str]:
    """Builds benches/ceiling.rs (``cargo build --release --example ceiling``) and returns the
    binary's path, or None and why not. Cargo's progress goes to stderr as it builds: from
    scratch it takes a minute or more."""
    cargo = shutil.which("cargo")
    if cargo is None:
        return None, "cargo is not on PATH"
    cmd = [cargo, "build", "--release", "--example", "ceiling", "--message-format=json-render-diagnostics"]
    try:
        done = subprocess.run(cmd, cwd=repo_root(), stdout=subprocess.PIPE, text=True, timeout=900)
    except subprocess.TimeoutExpired:
        return None, "cargo build timed out"
    if done.returncode != 0:
        return None, f"cargo build failed with exit status {done.returncode} (its messages are above)"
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
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])
