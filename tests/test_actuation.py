"""The actuation keywords (latency, current loop, supply voltage): off by default and then bit
for bit the report's task, an independent integration of the same model, the same numbers in
every front end, and bad values refused by name."""

from __future__ import annotations

import math
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from rollout_agreement import (
    assert_rollout_follows_vector_env,
    assert_sb3_vec_env_follows_single_envs,
    assert_vector_env_follows_single_envs,
)

import krang_env  # noqa: F401  (registers the ids)
from krang_env import KrangParams, TaskConfig
from krang_env._core import ASSUMED_CURRENT_TIME_CONSTANT, ASSUMED_SUPPLY_VOLTAGE
from krang_env.envs import KrangBalanceEnv, KrangBalanceVectorEnv

#: Every option at its "off" value, the unread resistance changed too.
EXPLICITLY_OFF = {
    "action_delay": 0.0,
    "action_delay_range": None,
    "current_time_constant": 0.0,
    "supply_voltage": None,
    "supply_voltage_range": None,
    "winding_resistance": 2.0,
}

#: Every option on, the latency and the bus drawn per episode; a low bus so that it binds.
ALL_ON = {
    "action_delay_range": (0.0, 3.5),
    "current_time_constant": ASSUMED_CURRENT_TIME_CONSTANT,
    "supply_voltage_range": (8.0, ASSUMED_SUPPLY_VOLTAGE),
}

#: The report's gains (section 4.2), x gain zeroed.
K = np.array([-225.8715, -70.5301, 0.0, -7.8310])


def test_the_options_are_off_by_default_and_read_back():
    defaults = TaskConfig.defaults()
    for name, value in EXPLICITLY_OFF.items():
        expected = 0.3 if name == "winding_resistance" else value
        assert defaults[name] == expected, name
    config = TaskConfig(**ALL_ON, winding_resistance=0.5)
    assert config.action_delay_range == (0.0, 3.5) and config.supply_voltage_range == (8.0, 24.0)
    assert TaskConfig(**config.to_dict()) == config and config != TaskConfig()


@pytest.mark.parametrize("task", [{}, {"noise_std": (0.01, 0.02, 0.0, 0.0), "kick_start": (0.0, 0.3)}])
def test_explicitly_off_options_are_the_default_task_bit_for_bit(task):
    """Seeded kicks, falls and next-step autoresets: every output is the default task's."""
    n, steps = 6, 400
    venvs = [
        KrangBalanceVectorEnv(n, max_episode_steps=150, initial_state_range=(0.3, 0.5, 0, 0), **task, **extra)
        for extra in ({}, EXPLICITLY_OFF)
    ]
    outs = [[venv.reset(seed=3)[0]] for venv in venvs]
    actions = np.random.default_rng(0).uniform(-60.0, 60.0, (steps, n, 1)).astype(np.float32)
    for venv, out in zip(venvs, outs):
        for a in actions:
            obs, reward, terminated, truncated, info = venv.step(a)
            out.append((obs, reward, terminated, truncated, info["state"], info["current"], info["force"]))
    ends = 0
    for a, b in zip(*outs):
        for x, y in zip(a, b):
            assert np.array_equal(x, y)
        if isinstance(a, tuple):
            ends += int(a[2].sum() + a[3].sum())
    assert ends > n


def test_the_registered_id_with_the_options_off_is_the_registered_id():
    envs = [gym.make("KrangBalance-v0"), gym.make("KrangBalance-v0", **EXPLICITLY_OFF)]
    first = [env.reset(seed=11)[0] for env in envs]
    assert np.array_equal(*first)
    rng = np.random.default_rng(2)
    for _ in range(600):
        action = rng.uniform(-50.0, 50.0, 1).astype(np.float32)
        a, b = (env.step(action) for env in envs)
        assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4]
        assert np.array_equal(a[4]["state"], b[4]["state"])
        if a[2] or a[3]:
            break


# -- An independent integration of the same model: scipy's DOP853 on eq. 19 with the motor ---

#: The reference's tolerances: ~1e-11 over a period, far below the comparison's.
REF_RTOL, REF_ATOL = 1e-10, 1e-12


def motor_rhs(p: KrangParams, reference: float, tau: float, voltage: float | None, resistance: float):
    """Eq. 19 written out here (independent of the core), extended by the current loop as a
    fifth state ``i_c`` (tau di_c/dt = u - i_c, or i_c = u without a lag) and the voltage bound
    ``(+-V - k_e omega_m) / R_m`` on the applied current."""
    m, M, b, inertia, g, l = p.body_mass, p.wheel_mass, p.viscous_friction, p.body_inertia, p.gravity, p.com_height
    kf, r, iw, im, eta = p.torque_per_amp, p.wheel_radius, p.wheel_inertia, p.rotor_inertia, p.gear_ratio
    ke = kf / (2.0 * eta)
    wheel = (m + M) * r + iw / r + eta**2 * im / r
    body = m * l * l + inertia + eta**2 * im
    rotor = eta**2 * im

    def applied(x) -> float:
        i = x[4] if tau > 0.0 else reference
        if voltage is None:
            return i
        omega_m = eta * (x[3] / r - x[1])
        return min(max(i, (-voltage - ke * omega_m) / resistance), (voltage - ke * omega_m) / resistance)

    def rhs(_t, x):
        u = applied(x)
        s, c = math.sin(x[0]), math.cos(x[0])
        coupling = m * l * c - rotor / r
        delta = wheel * body - r * coupling * coupling
        body_rhs = -kf * u + b * x[3] + m * g * l * s
        wheel_rhs = kf * u - b * x[3] + m * r * l * x[1] * x[1] * s
        phi_acc = (wheel * body_rhs - coupling * wheel_rhs) / delta
        x_acc = (-(m * r * l * c - rotor) * body_rhs + body * wheel_rhs) / delta
        di = (reference - x[4]) / tau if tau > 0.0 else 0.0
        return [x[1], phi_acc, x[3], x_acc, di]

    return rhs, applied


def reference_run(commands, delay, tau=0.0, voltage=None, resistance=0.3, period=0.002, limit=50.0):
    """The delayed, lagged, voltage-bounded loop by solve_ivp, period by period: period k holds
    command k - n - 1 until f T, then command k - n (0 before the episode), each piece
    integrated on its own (the reference changes there). Returns the states after each period
    and the applied currents at each period's end."""
    scipy_integrate = pytest.importorskip("scipy.integrate")
    p = KrangParams()
    whole, fraction = math.floor(delay), delay - math.floor(delay)
    held = [float(np.clip(c, -limit, limit)) for c in commands]

    def command(j: int) -> float:
        return held[j] if j >= 0 else 0.0

    x = np.zeros(5)
    states, currents = [], []
    for k in range(len(commands)):
        t0 = k * period
        split = t0 + fraction * period
        pieces = [(t0, split, command(k - whole - 1)), (split, t0 + period, command(k - whole))]
        for a, b, u in pieces:
            if b > a:
                rhs, applied = motor_rhs(p, u, tau, voltage, resistance)
                x = scipy_integrate.solve_ivp(rhs, (a, b), x, method="DOP853", rtol=REF_RTOL, atol=REF_ATOL).y[:, -1]
        states.append(x[:4].copy())
        currents.append(applied(x))
    return np.array(states), np.array(currents)


def env_run(commands, **task):
    env = KrangBalanceEnv(kick_probability=0.0, phi_limit=3.0, **task)
    env.reset(seed=0, options={"initial_state": [0.0, 0.0, 0.0, 0.0]})
    states, currents = [], []
    for c in commands:
        _, _, terminated, _, info = env.step(np.array([c], np.float32))
        assert not terminated
        states.append(info["state"])
        currents.append(info["current"])
    return np.array(states), np.array(currents)


#: Commands that swing the body and wheels: ±30 A, changing every 10 ms, as float32 (the
#: action's type) so that the reference holds the very currents the env does.
COMMANDS = [float(np.float32(30.0 * math.sin(0.9 * (k // 5)))) for k in range(300)]


def test_a_fractional_delay_matches_an_independent_integration():
    """RK4 with 1 ms substeps on a smooth problem: measured ~1e-10 rad off the reference."""
    tol = 1e-8  # rad, rad/s, m, m/s
    got, currents = env_run(COMMANDS, action_delay=2.6)
    ref, ref_currents = reference_run(COMMANDS, 2.6)
    assert np.max(np.abs(got - ref)) < tol, np.max(np.abs(got - ref))
    assert np.array_equal(currents, ref_currents)
    undelayed, _ = env_run(COMMANDS)
    assert np.max(np.abs(undelayed - ref)) > 1e3 * tol, "the delay is visible"


def test_the_current_loop_matches_an_independent_integration():
    """The lag alone (tau = 1 ms, as long as a substep) with a fractional delay: the lag is
    exact at every RK4 stage, so the step keeps RK4's order; measured 2.5e-7 off."""
    tol = 1e-6  # rad, rad/s, m, m/s
    task = {"action_delay": 1.3, "current_time_constant": 1e-3}
    got, currents = env_run(COMMANDS, **task)
    ref, ref_currents = reference_run(COMMANDS, 1.3, tau=1e-3)
    assert np.max(np.abs(got - ref)) < tol, np.max(np.abs(got - ref))
    assert np.max(np.abs(currents - ref_currents)) < 1e-8, "the lag's current is exact"
    lagless, _ = env_run(COMMANDS, action_delay=1.3)
    assert np.max(np.abs(lagless - ref)) > 1e2 * tol, "the lag is visible"


def test_the_voltage_bound_matches_an_independent_integration():
    """Lag and voltage bound (a 5 V bus: 16.7 A at rest, so the ±30 A commands hit it). Where
    the clip starts or stops inside an RK4 substep the applied current has a corner and the
    fixed step loses its order for that substep: measured 5.5e-5 off the adaptive reference
    at the default 1 ms substep, converging with the substep (1.4e-6 at 0.125 ms)."""
    task = {"action_delay": 1.3, "current_time_constant": 1e-3, "supply_voltage": 5.0}
    ref, ref_currents = reference_run(COMMANDS, 1.3, tau=1e-3, voltage=5.0)
    back_emf = 0.85 * (ref[:, 3] / 0.254 - ref[:, 1])
    bound = np.where(ref_currents > 0, 5.0 - back_emf, -5.0 - back_emf) / 0.3
    assert np.isclose(ref_currents, bound, atol=1e-9).sum() > 50, "the voltage bound binds"
    got, currents = env_run(COMMANDS, **task)
    assert np.max(np.abs(got - ref)) < 3e-4, np.max(np.abs(got - ref))
    fine, _ = env_run(COMMANDS, max_substep=1.25e-4, **task)
    assert np.max(np.abs(fine - ref)) < 5e-6, np.max(np.abs(fine - ref))
    unbounded, _ = env_run(COMMANDS, action_delay=1.3, current_time_constant=1e-3)
    assert np.max(np.abs(unbounded - ref)) > 1e-2, "the bound is visible"


# -- Every front end: the same numbers ---------------------------------------------------------


#: The two ways a batch steps an actuated env: every option on (each env through its own
#: actuator) and a whole-period latency alone (the delayed commands through the lane kernel).
BATCH_PATHS = [ALL_ON, {"action_delay": 2.0}]


@pytest.mark.parametrize("actuation", BATCH_PATHS)
def test_single_env_and_vector_env_agree_bit_for_bit_with_every_option_on(actuation):
    task = {**actuation, "initial_state_range": (0.3, 0.5, 0.0, 0.0), "kick_start": (0.0, 0.2)}
    delays, voltages = set(), set()

    def same_drive(i, venv, env):
        assert venv.batch.action_delay(i) == env.unwrapped.action_delay
        assert venv.batch.supply_voltage(i) == env.unwrapped.supply_voltage
        delays.add(env.unwrapped.action_delay)
        voltages.add(env.unwrapped.supply_voltage)

    n = 5
    assert_vector_env_follows_single_envs(task, seed=70, per_env=same_drive, n=n)
    if actuation is ALL_ON:
        assert all(0.0 <= d <= 3.5 for d in delays) and all(8.0 <= v <= 24.0 for v in voltages)
        assert len(delays) > 2 * n and len(voltages) > 2 * n, "each episode draws its own"
    else:
        assert delays == {2.0} and voltages == {None}


def test_sb3_vec_env_agrees_with_single_envs_with_every_option_on():
    assert_sb3_vec_env_follows_single_envs({**ALL_ON, "initial_state_range": (0.3, 0.0, 0.0, 0.0)})


@pytest.mark.parametrize("actuation", BATCH_PATHS)
def test_rollout_agrees_with_the_vector_env_bit_for_bit_with_every_option_on(actuation):
    assert_rollout_follows_vector_env({**actuation, "kick_probability": 0.0, "noise_std": (0.002, 0.0, 0.0, 0.0)})


def test_a_snapshot_keeps_the_commands_on_their_way():
    task = {"action_delay": 7.5, "current_time_constant": 2e-3, "supply_voltage_range": (10.0, 20.0)}
    env = KrangBalanceEnv(kick_probability=0.0, **task)
    env.reset(seed=5)
    for k in range(20):
        env.step(np.full(1, 10.0 * math.sin(k), np.float32))
    state = env.get_state()
    other = KrangBalanceEnv(kick_probability=0.0, **task)
    other.reset(seed=6)
    other.set_state(state)
    assert other.supply_voltage == env.supply_voltage
    for k in range(50):
        a = env.step(np.full(1, 3.0 * k, np.float32))
        b = other.step(np.full(1, 3.0 * k, np.float32))
        assert np.array_equal(a[0], b[0]) and a[1] == b[1] and a[4]["current"] == b[4]["current"]
    plain = KrangBalanceEnv(kick_probability=0.0, action_delay=2.0)
    plain.reset(seed=0)
    with pytest.raises(ValueError, match="another task"):
        plain.set_state(state)
    # The core refuses it too, where a batch's snapshot skips the task's fingerprint.
    with pytest.raises(ValueError, match="action_delay"):
        plain._batch.set_state(env._batch.get_state())


@pytest.mark.parametrize("task", [{"action_delay": 1.5}, {"action_delay_range": (0.5, 1.5)}])
def test_an_env_never_reset_pickles_and_its_copy_runs_as_it_does(task):
    """A task with a latency keeps a command history from construction on, so the snapshot of
    an env that was never reset (as ``gym.make`` returns it) restores into its twin."""
    env = KrangBalanceEnv(**task)
    copy_ = pickle.loads(pickle.dumps(env))
    assert data_equivalence(copy_.reset(seed=3), env.reset(seed=3), exact=True)
    for k in range(30):
        action = np.full(1, 5.0 * math.sin(k), np.float32)
        assert data_equivalence(copy_.step(action), env.step(action), exact=True)


# -- Bad values --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"action_delay": -1.0}, r"action_delay.*\[0, 250\]"),
        ({"action_delay": 251.0}, r"action_delay.*\[0, 250\]"),
        ({"action_delay": math.nan}, "action_delay"),
        ({"action_delay_range": (2.0, 1.0)}, "action_delay_range.*low <= high"),
        ({"action_delay_range": (0.0, 300.0)}, "action_delay_range.*250"),
        ({"action_delay_range": (0.0, 1.0), "action_delay": 1.0}, "action_delay_range.*action_delay is set"),
        ({"current_time_constant": -1e-3}, r"current_time_constant.*\[0, 1\] s"),
        ({"current_time_constant": math.inf}, "current_time_constant"),
        ({"supply_voltage": 0.0}, r"supply_voltage.*\(0, 1e4\] V"),
        ({"supply_voltage": -24.0}, "supply_voltage"),
        ({"supply_voltage_range": (0.0, 24.0)}, "supply_voltage_range.*> 0 V"),
        ({"supply_voltage_range": (30.0, 24.0)}, "supply_voltage_range.*low <= high"),
        ({"supply_voltage_range": (20.0, 24.0), "supply_voltage": 24.0}, "supply_voltage_range.*supply_voltage is set"),
        ({"winding_resistance": 0.0}, r"winding_resistance.*\(0, 100\] ohm"),
    ],
)
def test_bad_values_are_refused_by_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TaskConfig(**kwargs)
    with pytest.raises(ValueError, match=match):
        KrangBalanceVectorEnv(2, **kwargs)


@pytest.mark.parametrize("kwargs", [{"action_delay": "1"}, {"supply_voltage": "24"}, {"action_delay_range": 1.0}])
def test_values_of_the_wrong_type_are_type_errors(kwargs):
    with pytest.raises(TypeError, match=next(iter(kwargs))):
        TaskConfig(**kwargs)
