"""The gear backlash keywords (``backlash``, ``backlash_range``): off by default and then bit for
bit the report's task, an independent integration of the same hybrid model (gap, plastic
impact, release), the same numbers in every front end, snapshots taken in the gap, and bad
values refused by name."""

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
from krang_env._core import ASSUMED_CURRENT_TIME_CONSTANT, MAX_BACKLASH
from krang_env.envs import KrangBalanceEnv, KrangBalanceVectorEnv

#: Both keywords at their "off" values.
EXPLICITLY_OFF = {"backlash": 0.0, "backlash_range": None}

#: The width drawn per episode.
DRAWN = {"backlash_range": (0.002, 0.03)}

#: Backlash with every actuation option on (latency and bus drawn per episode, a low bus so
#: that the voltage bound, read at the rotor's speed, binds).
WITH_ACTUATION = {
    **DRAWN,
    "action_delay_range": (0.0, 3.5),
    "current_time_constant": ASSUMED_CURRENT_TIME_CONSTANT,
    "supply_voltage_range": (8.0, 24.0),
}

#: The report's gains (section 4.2), x gain zeroed.
K = np.array([-225.8715, -70.5301, 0.0, -7.8310])


def test_the_options_are_off_by_default_and_read_back():
    defaults = TaskConfig.defaults()
    assert defaults["backlash"] == 0.0 and defaults["backlash_range"] is None
    assert MAX_BACKLASH == 0.1
    config = TaskConfig(**DRAWN)
    assert config.backlash == 0.0 and config.backlash_range == (0.002, 0.03)
    assert TaskConfig(**config.to_dict()) == config and config != TaskConfig()
    assert TaskConfig(backlash=0.01).backlash == 0.01


@pytest.mark.parametrize("task", [{}, {"noise_std": (0.01, 0.02, 0.0, 0.0), "kick_start": (0.0, 0.3)}])
def test_explicitly_off_backlash_is_the_default_task_bit_for_bit(task):
    """Seeded kicks, falls and next-step autoresets: every output is the default task's, and
    the gear stays idle."""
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
    assert all(venvs[1].batch.gear(i) == (0.0, 0.0, 0) and venvs[1].batch.backlash(i) == 0.0 for i in range(n))


def test_the_registered_id_with_backlash_off_is_the_registered_id():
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


# -- An independent integration of the same hybrid model ---------------------------------------

#: The reference's tolerances: ~1e-11 over a period, far below the comparison's.
REF_RTOL, REF_ATOL = 1e-11, 1e-13


class HybridReference:
    """The geared model written out here, independent of the core: eq. 19 (the report's
    matrix) engaged, eq. 19 without the rotor plus ``J omega' = K_f u`` in the gap, the impact
    from the 3x3 mass matrix of ``(x, phi, psi)`` by numpy, and scipy's event location for
    contacts (``gap = +-w/2``) and releases (the mesh torque ``K_f u - J theta''`` reaching
    0)."""

    def __init__(self, width: float, params: KrangParams | None = None):
        p = params or KrangParams()
        self.p, self.w = p, width
        self.m, self.M, self.b = p.body_mass, p.wheel_mass, p.viscous_friction
        self.inertia, self.g, self.l = p.body_inertia, p.gravity, p.com_height
        self.kf, self.r, self.iw = p.torque_per_amp, p.wheel_radius, p.wheel_inertia
        self.j = p.gear_ratio**2 * p.rotor_inertia

    def accelerations(self, x, u, rotor):
        """(phi'', x'') of eq. 19 with the rotor's reflected inertia ``rotor`` (``J`` engaged,
        0 in the gap) and the drive torque ``K_f u`` on the wheel (0 in the gap)."""
        m, M, b, g, l, r = self.m, self.M, self.b, self.g, self.l, self.r
        s, c = math.sin(x[0]), math.cos(x[0])
        wheel = (m + M) * r + self.iw / r + rotor / r
        body = m * l * l + self.inertia + rotor
        coupling = m * l * c - rotor / r
        delta = wheel * body - r * coupling * coupling
        body_rhs = -self.kf * u + b * x[3] + m * g * l * s
        wheel_rhs = self.kf * u - b * x[3] + m * r * l * x[1] * x[1] * s
        phi_acc = (wheel * body_rhs - coupling * wheel_rhs) / delta
        x_acc = (-(m * r * l * c - rotor) * body_rhs + body * wheel_rhs) / delta
        return phi_acc, x_acc

    def mesh_torque(self, x, u):
        phi_acc, x_acc = self.accelerations(x, u, self.j)
        return self.kf * u - self.j * (x_acc / self.r - phi_acc)

    def impact(self, x):
        """Plastic impact of the six states in place: ``q' += M^-1 G P`` with ``G q'+ = 0``."""
        r, c = self.r, math.cos(x[0])
        mass = np.array(
            [
                [self.M + self.m + self.iw / r**2, self.m * self.l * c, 0.0],
                [self.m * self.l * c, self.m * self.l**2 + self.inertia, 0.0],
                [0.0, 0.0, self.j],
            ]
        )
        g = np.array([1.0 / r, -1.0, -1.0])
        v = np.array([x[3], x[1], x[5]])
        response = np.linalg.solve(mass, g)
        v = v - response * (g @ v) / (g @ response)
        x[3], x[1], x[5] = v

    def run(self, commands, period=0.002, limit=50.0):
        """The states after each period and the gear's ``(gap, rotor_rate, contact)``."""
        solve_ivp = pytest.importorskip("scipy.integrate").solve_ivp
        x = np.zeros(6)  # [phi, phidot, x, xdot, gap, omega]: mid-gap, the rotor with the wheel
        contact = 0
        states, gears = [], []
        for k, command in enumerate(commands):
            u = float(np.clip(command, -limit, limit))
            t, t1 = k * period, (k + 1) * period
            while t < t1 - 1e-15:
                if contact == 0:

                    def free(_t, y, u=u):
                        phi_acc, x_acc = self.accelerations(y, 0.0, 0.0)
                        return [y[1], phi_acc, y[3], x_acc, y[3] / self.r - y[1] - y[5], self.kf * u / self.j]

                    def low(_t, y):
                        return y[4] + 0.5 * self.w

                    def high(_t, y):
                        return y[4] - 0.5 * self.w

                    low.terminal, low.direction = True, -1
                    high.terminal, high.direction = True, 1
                    sol = solve_ivp(free, (t, t1), x, method="DOP853", rtol=REF_RTOL, atol=REF_ATOL, events=[low, high])
                    x, t = sol.y[:, -1].copy(), sol.t[-1]
                    if sol.status == 1:
                        side = -1 if sol.t_events[0].size else 1
                        x[4] = side * 0.5 * self.w
                        self.impact(x)
                        if side * self.mesh_torque(x, u) <= 0.0:
                            contact = side
                else:
                    side = contact

                    def engaged(_t, y, u=u):
                        phi_acc, x_acc = self.accelerations(y, u, self.j)
                        return [y[1], phi_acc, y[3], x_acc]

                    def pull(_t, y, u=u, side=side):
                        return side * self.mesh_torque(y, u)

                    pull.terminal, pull.direction = True, 1
                    if pull(t, x) > 0.0:
                        contact = 0
                        continue
                    sol = solve_ivp(engaged, (t, t1), x[:4], method="DOP853", rtol=REF_RTOL, atol=REF_ATOL, events=pull)
                    x[:4], t = sol.y[:, -1], sol.t[-1]
                    x[5] = x[3] / self.r - x[1]
                    if sol.status == 1:
                        contact = 0
            states.append(x[:4].copy())
            gears.append((x[4], x[5], contact))
        return np.array(states), gears


def env_run(commands, **task):
    env = KrangBalanceEnv(kick_probability=0.0, phi_limit=3.0, **task)
    env.reset(seed=0, options={"initial_state": [0.0, 0.0, 0.0, 0.0]})
    states, gears = [], []
    for c in commands:
        _, _, terminated, _, info = env.step(np.array([c], np.float32))
        assert not terminated
        states.append(info["state"])
        gears.append(env.gear)
    return np.array(states), gears


#: Commands that swing the body and wheels and reverse the drive: ±30 A, changing every 10 ms,
#: as float32 (the action's type) so that the reference holds the very currents the env does.
COMMANDS = [float(np.float32(30.0 * math.sin(0.9 * (k // 5)))) for k in range(300)]


def test_backlash_matches_an_independent_hybrid_integration():
    """RK4 with 1 ms substeps and the core's event location against DOP853 with scipy's
    event location: measured 2.9e-13 off (rad, rad/s, m, m/s) over 0.6 s with 33 changes of
    contact (9e-16 at 0.25 ms substeps); the gear's contact the same after every period."""
    tol = 1e-10
    width = 0.02
    got, gears = env_run(COMMANDS, backlash=width)
    ref, ref_gears = HybridReference(width).run(COMMANDS)
    error = np.max(np.abs(got - ref))
    assert error < tol, error
    assert [g[2] for g in gears] == [g[2] for g in ref_gears]
    gap_error = max(abs(a[0] - b[0]) + abs(a[1] - b[1]) for a, b in zip(gears, ref_gears))
    assert gap_error < tol, gap_error
    changes = sum(a[2] != b[2] for a, b in zip(gears, gears[1:]))
    assert changes > 20 and {g[2] for g in gears} == {-1, 0, 1}, "both walls and the gap are met"
    rigid, _ = env_run(COMMANDS)
    assert np.max(np.abs(rigid - ref)) > 1e3 * tol, "the backlash is visible"


# -- Every front end: the same numbers ---------------------------------------------------------

FRONT_END_TASKS = [DRAWN, WITH_ACTUATION]


@pytest.mark.parametrize("backlash", FRONT_END_TASKS)
def test_single_env_and_vector_env_agree_bit_for_bit(backlash):
    task = {**backlash, "initial_state_range": (0.3, 0.5, 0.0, 0.0), "kick_start": (0.0, 0.2)}
    widths, contacts = set(), set()

    def same_gear(i, venv, env):
        assert venv.batch.backlash(i) == env.unwrapped.backlash
        assert venv.batch.gear(i) == env.unwrapped.gear
        widths.add(env.unwrapped.backlash)
        contacts.add(env.unwrapped.gear[2])

    n = 5
    assert_vector_env_follows_single_envs(task, seed=70, per_env=same_gear, n=n)
    assert all(0.002 <= w <= 0.03 for w in widths) and len(widths) > 2 * n, "each episode draws its own"
    assert contacts == {-1, 0, 1}


def test_sb3_vec_env_agrees_with_single_envs():
    assert_sb3_vec_env_follows_single_envs({**WITH_ACTUATION, "initial_state_range": (0.3, 0.0, 0.0, 0.0)})


@pytest.mark.parametrize("backlash", FRONT_END_TASKS)
def test_rollout_agrees_with_the_vector_env_bit_for_bit(backlash):
    assert_rollout_follows_vector_env({**backlash, "kick_probability": 0.0, "noise_std": (0.002, 0.0, 0.0, 0.0)})


def test_the_same_seed_draws_the_same_episodes_and_another_seed_others():
    def episode(seed):
        env = KrangBalanceEnv(**DRAWN, kick_probability=0.0)
        env.reset(seed=seed)
        out = [env.backlash]
        for k in range(200):
            obs, *_ = env.step(np.full(1, 25.0 * math.sin(0.3 * k), np.float32))
            out.append((obs.tobytes(), env.gear))
        return out

    a, b, c = episode(4), episode(4), episode(5)
    assert a == b
    assert a[0] != c[0] and a[1:] != c[1:]


def test_a_snapshot_taken_in_the_gap_continues_bit_for_bit():
    task = {**DRAWN, "kick_probability": 0.0, "current_time_constant": 1e-3}
    env = KrangBalanceEnv(**task)
    env.reset(seed=5)
    command = lambda k: np.full(1, 20.0 * math.sin(0.5 * k), np.float32)  # noqa: E731
    k = 0
    while not (env.gear[2] == 0 and env.gear[0] != 0.0 and k > 10):
        env.step(command(k))
        k += 1
        assert k < 500, "the gear never was mid-gap"
    assert abs(env.gear[0]) < env.backlash / 2
    state = env.get_state()
    other = KrangBalanceEnv(**task)
    other.reset(seed=6)
    assert other.backlash != env.backlash
    other.set_state(state)
    assert other.backlash == env.backlash and other.gear == env.gear
    for j in range(k, k + 100):
        a, b = env.step(command(j)), other.step(command(j))
        assert np.array_equal(a[0], b[0]) and a[1] == b[1] and a[4]["current"] == b[4]["current"]
        assert env.gear == other.gear
    # Another task (a fixed width, the same drive) refuses the snapshot and keeps its state.
    fixed = KrangBalanceEnv(kick_probability=0.0, current_time_constant=1e-3, backlash=0.01)
    fixed.reset(seed=0)
    fixed.step(np.full(1, 5.0, np.float32))
    before, gear = fixed.state, fixed.gear
    with pytest.raises(ValueError, match="another task"):
        fixed.set_state(state)
    # The core refuses it too, where a batch's snapshot skips the task's fingerprint.
    with pytest.raises(ValueError, match="backlash"):
        fixed._batch.set_state(env._batch.get_state())
    assert np.array_equal(fixed.state, before) and fixed.gear == gear


@pytest.mark.parametrize("task", [{"backlash": 0.01}, DRAWN])
def test_an_env_never_reset_pickles_and_its_copy_runs_as_it_does(task):
    """The snapshot of an env that was never reset (as ``gym.make`` returns it), its gear
    idle, restores into its twin."""
    env = KrangBalanceEnv(**task)
    copy_ = pickle.loads(pickle.dumps(env))
    assert data_equivalence(copy_.reset(seed=3), env.reset(seed=3), exact=True)
    assert copy_.backlash == env.backlash > 0.0
    for k in range(30):
        action = np.full(1, 5.0 * math.sin(k), np.float32)
        assert data_equivalence(copy_.step(action), env.step(action), exact=True)
        assert copy_.gear == env.gear


# -- Bad values --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"backlash": -1e-3}, r"backlash.*\[0, 0.1\] rad"),
        ({"backlash": 0.2}, r"backlash.*\[0, 0.1\] rad"),
        ({"backlash": math.nan}, "backlash"),
        ({"backlash": math.inf}, "backlash"),
        ({"backlash_range": (0.02, 0.01)}, "backlash_range.*low <= high"),
        ({"backlash_range": (-0.01, 0.01)}, "backlash_range.*0 <= low"),
        ({"backlash_range": (0.0, 0.5)}, "backlash_range.*0.1"),
        ({"backlash_range": (math.nan, 0.01)}, "backlash_range"),
        ({"backlash_range": (0.0, math.inf)}, "backlash_range"),
        ({"backlash_range": (0.0, 0.01), "backlash": 0.01}, "backlash_range.*backlash is set"),
    ],
)
def test_bad_values_are_refused_by_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TaskConfig(**kwargs)
    with pytest.raises(ValueError, match=match):
        KrangBalanceVectorEnv(2, **kwargs)
    with pytest.raises(ValueError, match=match):
        KrangBalanceEnv(**kwargs)


@pytest.mark.parametrize("kwargs", [{"backlash": "0.01"}, {"backlash_range": 0.01}, {"backlash_range": (0.0,)}])
def test_values_of_the_wrong_type_are_type_errors(kwargs):
    with pytest.raises(TypeError, match=next(iter(kwargs))):
        TaskConfig(**kwargs)
