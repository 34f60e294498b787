"""Hostile sizes, hang-prone inputs, Ctrl-C, two threads on one batch and fork: each probe runs in a child interpreter,
so that an abort, a hang or a deadlock fails one test (by exit status or timeout) instead of
taking pytest down with it. The timeouts bound calls that must return; they measure nothing."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import krang_env._core as core

#: Seconds a probe that must not hang may take: far above what any of them needs on a
#: loaded machine, far below "never".
PROBE_TIMEOUT = 120.0


def run_child(code: str, timeout: float = PROBE_TIMEOUT) -> subprocess.CompletedProcess:
    """Runs ``code`` in a fresh interpreter and returns its result (stdout, stderr, status)."""
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=timeout
    )


def outcomes(result: subprocess.CompletedProcess) -> dict[str, str]:
    """The child's ``label: ExceptionName: message`` lines as ``{label: "ExceptionName: message"}``."""
    assert result.returncode == 0, f"child died with {result.returncode}: {result.stderr[-2000:]}"
    return dict(line.split(": ", 1) for line in result.stdout.splitlines() if ": " in line)


PROBE = """
import numpy as np, gymnasium as gym
import krang_env
from krang_env._core import Batch, KalmanBank, TaskConfig, rollout

def probe(label, call):
    try:
        call()
        print(f"{label}: returned")
    except BaseException as e:  # a PanicException is a BaseException
        print(f"{label}: {type(e).__name__}: {e}")
"""

HUGE_SIZES = {
    "make_vec 2**62": ("gym.make_vec('KrangBalance-v0', num_envs=2**62)", "num_envs"),
    "make_vec 2**24 + 1": ("gym.make_vec('KrangBalance-v0', num_envs=2**24 + 1)", "num_envs"),
    "KrangVecEnv 2**62": ("__import__('krang_env.integrations.sb3', fromlist=['x']).KrangVecEnv(2**62)", "num_envs"),
    "KalmanBank 2**62": ("KalmanBank(2**62)", "num_filters"),
    "KalmanBank 2**64 - 1": ("KalmanBank(2**64 - 1)", "num_filters"),
    "Batch 2**64 - 1": ("Batch(TaskConfig(), 2**64 - 1)", "num_envs"),
    "rollout steps 2**64 - 1": ("rollout(np.zeros(4), np.zeros(4), 2**64 - 1, TaskConfig())", "steps"),
    "rollout steps 2**62": ("rollout(np.zeros(4), np.zeros(4), 2**62, TaskConfig(), record_every=2**62)", "steps"),
    "rollout record_every 2**64": (
        "rollout(np.zeros(4), np.zeros(4), 10, TaskConfig(), record_every=2**64)",
        "record_every",
    ),
    "Batch threads 10**4": ("Batch(TaskConfig(), 4, num_threads=10**4)", "num_threads"),
    "rollout threads 2**40": ("rollout(np.zeros(4), np.zeros(4), 10, TaskConfig(), num_threads=2**40)", "num_threads"),
}


def test_huge_sizes_raise_a_named_value_error_instead_of_aborting():
    calls = "\n".join(f"probe({label!r}, lambda: {call})" for label, (call, _) in HUGE_SIZES.items())
    got = outcomes(run_child(PROBE + calls))
    for label, (_, name) in HUGE_SIZES.items():
        assert got[label].startswith("ValueError: "), (label, got[label])
        assert name in got[label], (label, got[label])


def test_sizes_that_cannot_be_allocated_raise_memory_error():
    # Under an address-space limit the largest accepted batch cannot be allocated: the core
    # must report that, not abort the interpreter.
    code = (
        PROBE
        + """
import resource
with open("/proc/self/status") as f:
    vm = next(int(line.split()[1]) * 1024 for line in f if line.startswith("VmSize:"))
resource.setrlimit(resource.RLIMIT_AS, (vm + (1 << 30), resource.RLIM_INFINITY))
probe("batch", lambda: Batch(TaskConfig(), 2**24))
probe("kalman", lambda: KalmanBank(2**24))
probe("rollout", lambda: rollout(np.zeros(4), np.zeros((2**16, 4)), 1000, TaskConfig(kick_probability=0.0)))
probe("still alive", lambda: Batch(TaskConfig(), 4).reset())
"""
    )
    got = outcomes(run_child(code))
    assert got["batch"].startswith("MemoryError: num_envs"), got["batch"]
    assert got["kalman"].startswith("MemoryError: num_filters"), got["kalman"]
    assert got["rollout"].startswith("MemoryError: steps"), got["rollout"]
    assert got["still alive"] == "returned"


#: Array arguments that cost NumPy no memory (broadcast views) but stand for more elements
#: than the machine can hold, or more rows than there can be envs: each is refused by name
#: before any copy (the conversion used to copy first and abort the interpreter).
HUGE_ARRAYS = {
    "rollout initial_states 2**31 rows": (
        "rollout(np.zeros(4), np.broadcast_to(np.zeros(4), (2**31, 4)), 1, TaskConfig())",
        "ValueError: initial_states has 2147483648 rows",
    ),
    "rollout initial_states 2**24 + 1 rows": (
        "rollout(np.zeros(4), np.zeros((2**24 + 1, 4)), 1, TaskConfig())",
        "ValueError: initial_states has 16777217 rows",
    ),
    "rollout gains 2**31 rows": (
        "rollout(np.broadcast_to(np.zeros(4), (2**31, 4)), np.zeros(4), 1, TaskConfig())",
        "ValueError: gains has 2147483648 rows",
    ),
    "lqr A of 2**40 elements": (
        "krang_env.lqr(np.broadcast_to(np.zeros(1), (2**20, 2**20)), np.zeros((2**20, 1)), np.eye(1), 1.0)",
        "ValueError: A has shape [1048576, 1048576]",
    ),
}


def test_huge_array_arguments_are_refused_by_name_before_any_copy():
    calls = "\n".join(f"probe({label!r}, lambda: {call})" for label, (call, _) in HUGE_ARRAYS.items())
    got = outcomes(run_child(PROBE + calls + "\nprobe('still alive', lambda: Batch(TaskConfig(), 4).reset())"))
    for label, (_, expected) in HUGE_ARRAYS.items():
        assert got[label].startswith(expected), (label, got[label])
    assert got["still alive"] == "returned"


HANG_PRONE = {
    "max_substep 1e-300": "TaskConfig(max_substep=1e-300)",
    "control_period 1e300": "TaskConfig(control_period=1e300, max_substep=1e300)",
    "action_repeat 2**62": "TaskConfig(action_repeat=2**62)",
    "rollout steps only capped by record_every": (
        "rollout(np.zeros(4), np.zeros(4), 10**15, TaskConfig(), record_every=10**15)"
    ),
    "simulate max_substep 1e-300": "krang_env.simulate(np.zeros(4), 1.0, max_substep=1e-300)",
    "simulate duration 1e12": "krang_env.simulate(np.zeros(4), 1e12)",
    "LQRPolicy control_period 10": "krang_env.LQRPolicy(control_period=10.0)",
}


def test_hang_prone_inputs_are_refused_by_name_within_a_time_bound():
    calls = "\n".join(f"probe({label!r}, lambda: {call})" for label, call in HANG_PRONE.items())
    got = outcomes(run_child(PROBE + calls, timeout=PROBE_TIMEOUT))
    for label, result in got.items():
        assert result.startswith("ValueError: invalid "), (label, result)
    assert "control_period" in got["LQRPolicy control_period 10"]
    assert "max_substep" in got["max_substep 1e-300"]
    assert "action_repeat" in got["action_repeat 2**62"]


INTERRUPTIBLE = {
    # About 1e10 RK4 substeps each: minutes of work, unless Ctrl-C stops it.
    "rollout": (
        "rollout(np.zeros(4), np.zeros((64, 4)), 50_000_000, TaskConfig(kick_probability=0.0), record_every=50_000_000)"
    ),
    "rollout threads": (
        "rollout(np.zeros(4), np.zeros((64, 4)), 50_000_000, TaskConfig(kick_probability=0.0),"
        " record_every=50_000_000, num_threads=2)"
    ),
    "simulate": "krang_env.simulate(np.zeros(4), 1e4, max_substep=2e-6)",
}


@pytest.mark.parametrize("label", INTERRUPTIBLE)
def test_ctrl_c_stops_a_long_native_call_with_keyboard_interrupt(label):
    code = (
        PROBE
        + f"""
import signal, sys, time
# Python ignores Ctrl-C in a process started with SIGINT ignored (a shell's background job
# without job control hands that on): restore the handler, so that the probe tests the core.
signal.signal(signal.SIGINT, signal.default_int_handler)
print("ready", flush=True)
start = time.monotonic()
try:
    {INTERRUPTIBLE[label]}
    print("finished", flush=True)
except KeyboardInterrupt:
    print("KeyboardInterrupt", flush=True)
"""
    )
    child = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(code)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert child.stdout.readline().strip() == "ready"
        time.sleep(1.0)  # well inside the call
        child.send_signal(signal.SIGINT)
        out, err = child.communicate(timeout=PROBE_TIMEOUT)
    finally:
        child.kill()
    assert child.returncode == 0, err[-2000:]
    assert out.strip() == "KeyboardInterrupt", (out, err[-2000:])


#: A raw batch whose step integrates for minutes: 65536 envs upright at rest (no kick, so none
#: falls and ends its step early) through 500000 periods of 2 RK4 substeps, the most one step
#: may take; far past PROBE_TIMEOUT, so a step that ignored Ctrl-C would fail by timeout, not
#: pass by the KeyboardInterrupt Python raises once the call returns.
LONG_STEP = """
import signal, sys, threading, time
import numpy as np
from krang_env._core import Batch, TaskConfig
signal.signal(signal.SIGINT, signal.default_int_handler)
config = TaskConfig(kick_probability=0.0, initial_state_range=(0.0, 0.0, 0.0, 0.0), action_repeat=500_000,
                    max_episode_steps=None)
batch = Batch(config, 65536, num_threads=THREADS)
batch.reset()
"""


def _interrupt_long_step(code: str) -> list[str]:
    """Runs ``code`` (which prints "ready" right before a long step) in a child, sends it
    Ctrl-C a second later and returns its output lines."""
    child = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(code)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert child.stdout.readline().strip() == "ready"
        time.sleep(1.0)  # well inside the step
        child.send_signal(signal.SIGINT)
        out, err = child.communicate(timeout=PROBE_TIMEOUT)
    finally:
        child.kill()
    assert child.returncode == 0, err[-2000:]
    return out.strip().splitlines()


@pytest.mark.parametrize("threads", [1, 2])
def test_ctrl_c_stops_a_long_batch_step_and_the_batch_asks_for_a_reset(threads):
    code = (
        LONG_STEP.replace("THREADS", str(threads))
        + """
def probe(label, call):
    try:
        call()
        print(f"{label}: returned", flush=True)
    except BaseException as e:
        print(f"{label}: {type(e).__name__}: {e}", flush=True)

print("ready", flush=True)
probe("step", lambda: batch.step(np.zeros(65536)))
probe("step again", lambda: batch.step(np.zeros(65536)))
probe("get_state", batch.get_state)
probe("masked reset", lambda: batch.reset(mask=[True] * 65535 + [False]))
probe("step after a masked reset", lambda: batch.step(np.zeros(65536)))
probe("reset", batch.reset)
probe("get_state after reset", batch.get_state)
"""
    )
    got = dict(line.split(": ", 1) for line in _interrupt_long_step(code))
    assert got["step"] == "KeyboardInterrupt: interrupted" or got["step"].startswith("KeyboardInterrupt"), got
    for label in ("step again", "get_state", "step after a masked reset"):
        assert got[label].startswith("RuntimeError: the last step was interrupted part-way"), (label, got[label])
        assert "reset every env" in got[label]
    assert got["masked reset"] == "returned"
    assert got["reset"] == "returned"
    assert got["get_state after reset"] == "returned"


def test_a_batch_used_by_a_second_thread_during_a_step_says_so():
    # The main thread steps (with the GIL released); a second thread calls the batch meanwhile,
    # then stops the step with Ctrl-C so that the probe ends.
    code = (
        LONG_STEP.replace("THREADS", "1")
        + """
results = {}

def meanwhile():
    time.sleep(0.5)  # the main thread is in its step by then
    for label, call in {
        "step": lambda: batch.step(np.zeros(65536)),
        "reset": batch.reset,
        "state": lambda: batch.state(0),
        "get_state": batch.get_state,
        "seed": lambda: batch.seed([(0, 1)]),
        "config": lambda: batch.config,
        "num_envs": lambda: batch.num_envs,
    }.items():
        try:
            value = call()
            results[label] = f"returned {value!r}" if label == "num_envs" else "returned"
        except BaseException as e:
            results[label] = f"{type(e).__name__}: {e}"
    signal.raise_signal(signal.SIGINT)

print("ready", flush=True)
threading.Thread(target=meanwhile).start()
try:
    batch.step(np.zeros(65536))
    print("main: finished", flush=True)
except KeyboardInterrupt:
    print("main: KeyboardInterrupt", flush=True)
for label, result in results.items():
    print(f"{label}: {result}", flush=True)
"""
    )
    child = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=PROBE_TIMEOUT
    )
    assert child.returncode == 0, child.stderr[-2000:]
    got = dict(line.split(": ", 1) for line in child.stdout.strip().splitlines()[1:])
    assert got.pop("main") == "KeyboardInterrupt", got
    assert got.pop("num_envs") == "returned 65536"
    for label, result in got.items():
        assert result.startswith("RuntimeError: this Batch is in use by another thread;"), (label, result)
        assert "Already" not in result


FORK = """
import multiprocessing as mp, numpy as np, gymnasium as gym
import krang_env
from krang_env.integrations.sb3 import KrangVecEnv

def step_in_child(env, actions, conn):
    obs = [env.step(actions)[0] for _ in range(3)]
    conn.send(np.stack(obs))
    conn.close()

def sb3_step_in_child(venv, actions, conn):
    out = []
    for _ in range(3):
        venv.step_async(actions)
        out.append(venv.step_wait()[0])
    conn.send(np.stack(out))
    conn.close()

if __name__ == "__main__":
    ctx = mp.get_context("fork")
    n = 1024  # enough envs for the step to use both threads
    env = gym.make_vec("KrangBalance-v0", num_envs=n, num_threads=2)
    env.reset(seed=3)
    actions = np.linspace(-5.0, 5.0, n, dtype=np.float32)[:, None]
    env.step(actions)  # the pool's threads are running now
    venv = KrangVecEnv(n, "KrangBalance-v0", num_threads=2, seed=4)
    venv.reset()
    venv.step_async(actions)
    venv.step_wait()
    for target, source in ((step_in_child, env), (sb3_step_in_child, venv)):
        parent_end, child_end = ctx.Pipe()
        child = ctx.Process(target=target, args=(source, actions, child_end))
        child.start()
        child.join(60)
        assert child.exitcode == 0, f"child exit code {child.exitcode} (None: still running)"
        from_child = parent_end.recv()
        if source is env:
            here = np.stack([env.step(actions)[0] for _ in range(3)])
        else:
            here = []
            for _ in range(3):
                venv.step_async(actions)
                here.append(venv.step_wait()[0])
            here = np.stack(here)
        assert np.array_equal(from_child, here), "the child's steps differ from the parent's"
    print("ok")
"""


def test_a_forked_child_steps_what_it_inherited():
    result = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(FORK)], capture_output=True, text=True, timeout=PROBE_TIMEOUT
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip() == "ok"


# ------------------------------------------------------------------------------------------
# Inputs that could only produce non-finite physics, and the Riccati solutions that exist
# ------------------------------------------------------------------------------------------

NON_FINITE_PRONE = [
    ("phi_bias", lambda: core.TaskConfig(phi_bias=1e300)),
    ("initial_state_range", lambda: core.TaskConfig(initial_state_range=[0.0, 0.0, 1e39, 0.0])),
    ("noise_std", lambda: core.TaskConfig(noise_std=[1e300, 0.0, 0.0, 0.0])),
    ("kick_magnitude", lambda: core.TaskConfig(kick_magnitude=(0.0, 1e12))),
    ("body_mass", lambda: core.KrangParams(body_mass=1e300)),
    ("gear_ratio", lambda: core.KrangParams(gear_ratio=1e200)),
    ("wheel_inertia", lambda: core.KrangParams(wheel_inertia=1e-300)),
    ("param_ranges", lambda: core.TaskConfig(param_ranges={"gear_ratio": (1.0, 1e6)})),
    ("impulse", lambda: core.simulate(np.zeros(4), 0.1, impulse=(1e12, 0.0, 0.1))),
    ("initial_state", lambda: core.simulate([0.0, 0.0, 1e39, 0.0], 0.1)),
    ("state", lambda: core.dynamics([0.0, 1e200, 0.0, 0.0], 0.0)),
    ("initial_states", lambda: core.rollout(np.zeros(4), [0.0, 0.0, 1e39, 0.0], 10, core.TaskConfig())),
]


@pytest.mark.parametrize("name, call", NON_FINITE_PRONE, ids=[n for n, _ in NON_FINITE_PRONE])
def test_inputs_that_can_only_give_non_finite_physics_are_refused_with_their_range(name, call):
    with pytest.raises(ValueError, match=f"invalid {name}: .*(must be|outside its range)"):
        call()


def test_a_rejected_reset_state_leaves_the_env_unchanged():
    import gymnasium as gym

    env = gym.make("KrangBalance-v0")
    env.reset(seed=5)
    twin = gym.make("KrangBalance-v0")
    twin.reset(seed=5)
    with pytest.raises(ValueError, match="initial_state"):
        env.reset(options={"initial_state": [0.0, 0.0, 1e39, 0.0]})
    for _ in range(5):
        a, b = env.step(np.array([1.0], dtype=np.float32)), twin.step(np.array([1.0], dtype=np.float32))
        assert np.array_equal(a[0], b[0]) and a[1] == b[1]


def test_the_edges_of_the_accepted_ranges_give_finite_physics():
    extreme = core.TaskConfig(
        phi_bias=np.pi,
        initial_state_range=[1e5, 100.0, 1e6, 100.0],
        noise_std=[1e5, 100.0, 1e6, 100.0],
        kick_magnitude=(1e5, 1e5),
        kick_start=(0.0, 0.0),
        max_current=None,
    )
    batch = core.Batch(extreme, 16)
    batch.seed([(i, i) for i in range(16)])
    obs, (state, *_rest) = batch.reset()
    for _ in range(20):
        obs, reward, *_rest, (state, current, force, time, _diverged), _final = batch.step(np.zeros(16))
        assert np.isfinite(obs).all() and np.isfinite(state).all() and np.isfinite(reward).all()


def test_lqr_finds_the_stabilising_solution_of_an_unweighted_unstable_mode():
    scipy_linalg = pytest.importorskip("scipy.linalg")
    k, s, e = core.lqr(1.0, 1.0, 0.0, 1.0)
    assert s[0, 0] == pytest.approx(2.0, rel=1e-12) and k[0, 0] == pytest.approx(2.0, rel=1e-12)
    assert e[0].real == pytest.approx(-1.0, rel=1e-12)
    a = np.array([[1.0, 0.0], [0.0, -1.0]])
    b = np.array([[1.0], [1.0]])
    q = np.diag([0.0, 1.0])
    k, s, e = core.lqr(a, b, q, 1.0)
    np.testing.assert_allclose(s, scipy_linalg.solve_continuous_are(a, b, q, np.eye(1)), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.sort_complex(e), np.sort_complex(np.linalg.eigvals(a - b @ k)), atol=1e-12)
    assert (e.real < 0).all()
    k, s, e = core.dlqr(2.0, 1.0, 0.0, 1.0)
    assert s[0, 0] == pytest.approx(3.0, rel=1e-12) and abs(e[0]) == pytest.approx(0.5, rel=1e-12)
    ad = np.diag([1.5, 0.5])
    np.testing.assert_allclose(
        core.dlqr(ad, b, q, 1.0)[1], scipy_linalg.solve_discrete_are(ad, b, q, np.eye(1)), rtol=1e-10, atol=1e-12
    )


def test_lqr_raises_only_when_no_stabilising_solution_exists():
    # A mode on the imaginary axis (unit circle) that Q does not see: nothing can move it off
    # the boundary with finite cost.
    with pytest.raises(core.NumericalError, match="no stabilising solution"):
        core.lqr(0.0, 1.0, 0.0, 1.0)
    with pytest.raises(core.NumericalError, match="no stabilising solution"):
        core.dlqr(1.0, 1.0, 0.0, 1.0)
    with pytest.raises(core.NumericalError, match="stabilis"):
        core.lqr(np.diag([1.0, 2.0]), np.array([[1.0], [0.0]]), np.eye(2), 1.0)
