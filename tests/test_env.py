"""Tests of KrangBalanceEnv and its registered ids."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import TimeLimit

import krang_env
from krang_env import KrangParams
from krang_env.envs import KrangBalanceEnv
from krang_env.envs.registration import MAX_EPISODE_STEPS, VARIANTS

IDS = list(VARIANTS)

#: The report's LQR gains (Q = I, R = 1), u = -K s.
K = np.array([-225.8715, -70.5301, 0.0, -7.8310])

#: Gymnasium's own ignore list (tests/envs/test_envs.py).
CHECK_ENV_IGNORE_WARNINGS = [
    f"\x1b[33mWARN: {message}\x1b[0m"
    for message in [
        "A Box observation space minimum value is -infinity. This is probably too low.",
        "A Box observation space maximum value is infinity. This is probably too high.",
        "For Box action spaces, we recommend using a symmetric and normalized space (range=[-1, 1] or [0, 1]). "
        "See https://stable-baselines3.readthedocs.io/en/master/guide/rl_tips.html for more information.",
    ]
]

SB3_ACTION_WARNING = "We recommend you to use a symmetric and normalized Box action space (range=[-1, 1])"


def lqr_command(state) -> float:
    """u = -K s, summed left to right in float64 as the Rust `simulate` does, so that the env
    fed this command and `simulate` see bit-identical currents."""
    s = [float(v) for v in state]
    k = [float(v) for v in K]
    return -(k[0] * s[0] + k[1] * s[1] + k[2] * s[2] + k[3] * s[3])


def lqr_action(obs) -> np.ndarray:
    return np.array([lqr_command(obs)], dtype=np.float32)


def same_info(a: dict, b: dict) -> bool:
    return (
        a.keys() == b.keys()
        and np.array_equal(a["state"], b["state"])
        and a["current"] == b["current"]
        and a["force"] == b["force"]
        and a["time"] == b["time"]
    )


def record_episodes(env, seed, actions):
    """Steps `env` under `actions`, resetting (unseeded) after each episode end."""
    obs, info = env.reset(seed=seed)
    records = [("reset", obs.copy(), info)]
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        records.append(("step", obs.copy(), reward, terminated, truncated, info))
        if terminated or truncated:
            obs, info = env.reset()
            records.append(("reset", obs.copy(), info))
    return records


def assert_same_records(a, b):
    assert len(a) == len(b)
    for ra, rb in zip(a, b):
        assert ra[0] == rb[0]
        assert ra[1].dtype == rb[1].dtype == np.float32
        assert ra[1].tobytes() == rb[1].tobytes()
        if ra[0] == "step":
            assert ra[2] == rb[2] and ra[3] == rb[3] and ra[4] == rb[4]
        assert same_info(ra[-1], rb[-1])


# ----------------------------------------------------------------------------------------------
# Checkers
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env(env_id, render_mode):
    env = gym.make(env_id, render_mode=render_mode)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    unexpected = [str(w.message) for w in caught if str(w.message) not in CHECK_ENV_IGNORE_WARNINGS]
    assert unexpected == []
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_sb3_check_env(env_id):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env)
    action_warnings = [w for w in caught if str(w.message).startswith(SB3_ACTION_WARNING)]
    others = [f"{w.category.__name__}: {w.message}" for w in caught if w not in action_warnings]
    assert others == []
    assert len(action_warnings) <= 1
    assert all(issubclass(w.category, UserWarning) for w in action_warnings)
    env.close()


# ----------------------------------------------------------------------------------------------
# Registration
# ----------------------------------------------------------------------------------------------


def test_make_with_module_prefix_in_a_fresh_interpreter():
    code = "\n".join(
        [
            "import sys",
            "import gymnasium as gym",
            "assert 'krang_env' not in sys.modules",
            "env = gym.make('krang_env:KrangBalance-v0')",
            "assert 'krang_env' in sys.modules",
            "obs, info = env.reset(seed=0)",
            "obs, r, term, trunc, info = env.step(env.action_space.sample())",
            "assert obs.shape == (4,) and obs.dtype.name == 'float32'",
            "print(type(env.unwrapped).__name__, env.spec.id, env.spec.max_episode_steps)",
        ]
    )
    environ = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=environ)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["KrangBalanceEnv", "KrangBalance-v0", "5000"]


@pytest.mark.parametrize("env_id", IDS)
def test_make_after_import(env_id):
    assert env_id in gym.registry
    env = gym.make(env_id)
    assert isinstance(env.unwrapped, KrangBalanceEnv)
    # 10 s of decisions: 5000 at 2 ms, 500 for the id that holds each action for 10 periods.
    repeat = VARIANTS[env_id][0].get("action_repeat", 1)
    assert env.spec.max_episode_steps * repeat == MAX_EPISODE_STEPS == 5000
    assert env.spec.kwargs == VARIANTS[env_id][0]
    assert env.spec.vector_entry_point == "krang_env.envs:KrangBalanceVectorEnv"
    wrappers = []
    e = env
    while isinstance(e, gym.Wrapper):
        wrappers.append(type(e))
        e = e.env
    assert TimeLimit in wrappers
    env.close()


def test_register_envs_is_idempotent():
    before = {k: gym.registry[k] for k in IDS}
    krang_env.register_envs()
    assert all(gym.registry[k] is before[k] for k in IDS)


def test_lqr_episode_is_truncated_after_exactly_5000_steps():
    env = gym.make("KrangBalance-v0")
    obs, info = env.reset(seed=0)
    assert env.unwrapped.impulse is not None, "the LQR must survive the default kick"
    steps = 0
    while True:
        obs, reward, terminated, truncated, info = env.step(lqr_action(obs))
        steps += 1
        assert not terminated, f"LQR fell at step {steps}"
        if truncated:
            break
        assert steps < 5000, "not truncated at step 5000"
    assert steps == 5000
    assert info["time"] == 10.0
    assert abs(info["state"][0]) < 0.05
    env.close()


# ----------------------------------------------------------------------------------------------
# Spaces and saturation
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("env_id", IDS)
def test_spaces(env_id):
    env = gym.make(env_id)
    obs_space, act_space = env.observation_space, env.action_space
    assert isinstance(obs_space, gym.spaces.Box)
    assert obs_space.dtype == np.float32 and obs_space.shape == (4,)
    assert np.all(np.isneginf(obs_space.low)) and np.all(np.isposinf(obs_space.high))
    limit = 200.0 if env_id == "KrangBalanceUnsaturated-v0" else 50.0
    assert isinstance(act_space, gym.spaces.Box)
    assert act_space == gym.spaces.Box(-limit, limit, (1,), np.float32)
    obs, info = env.reset(seed=1)
    assert obs.dtype == np.float32 and obs in obs_space
    assert set(info) == {"state", "current", "force", "time", "diverged"}
    assert info["state"].dtype == np.float64 and info["state"].shape == (4,)
    assert info["current"] == 0.0 and info["force"] == 0.0 and info["time"] == 0.0
    obs, reward, terminated, truncated, info = env.step(act_space.sample())
    assert obs.dtype == np.float32 and obs in obs_space
    assert isinstance(reward, float) and isinstance(terminated, bool) and isinstance(truncated, bool)
    # One step is action_repeat control periods of 2 ms.
    periods = VARIANTS[env_id][0].get("action_repeat", 1)
    assert info["time"] == pytest.approx(0.002 * periods, abs=1e-15)
    env.close()


@pytest.mark.parametrize("command, applied", [(80.0, 50.0), (-80.0, -50.0), (1e30, 50.0), (30.0, 30.0)])
def test_current_is_saturated_at_50_A(command, applied):
    env = KrangBalanceEnv()
    env.reset(seed=0)
    _, _, terminated, _, info = env.step(np.array([command]))
    assert info["current"] == applied
    assert not terminated


@pytest.mark.parametrize("command", [80.0, -150.0])
def test_unsaturated_variant_applies_the_command(command):
    env = gym.make("KrangBalanceUnsaturated-v0")
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([command], dtype=np.float32))
    assert info["current"] == command


def test_exact_sensors_observe_the_true_state():
    env = KrangBalanceEnv()
    obs, info = env.reset(seed=3)
    for _ in range(50):
        assert np.array_equal(obs, info["state"].astype(np.float32))
        assert np.array_equal(info["state"], env.state)
        obs, _, _, _, info = env.step(lqr_action(obs))


# ----------------------------------------------------------------------------------------------
# Determinism
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_gives_identical_episodes(env_id):
    limit = gym.make(env_id).action_space.high[0]
    actions = np.random.default_rng(0).uniform(-limit, limit, (400, 1)).astype(np.float32)
    a = record_episodes(gym.make(env_id, max_episode_steps=120), 42, actions)
    b = record_episodes(gym.make(env_id, max_episode_steps=120), 42, actions)
    assert sum(r[0] == "reset" for r in a) >= 3, "several episodes must be covered"
    assert_same_records(a, b)


@pytest.mark.parametrize("env_id", IDS)
def test_different_seeds_give_different_episodes(env_id):
    actions = np.zeros((20, 1), dtype=np.float32)
    a = record_episodes(gym.make(env_id), 1, actions)
    b = record_episodes(gym.make(env_id), 2, actions)
    assert not np.array_equal(a[0][1], b[0][1])
    assert not np.array_equal(a[-1][1], b[-1][1])
    ea, eb = gym.make(env_id), gym.make(env_id)
    ea.reset(seed=1)
    eb.reset(seed=2)
    assert ea.unwrapped.impulse != eb.unwrapped.impulse


def test_unseeded_reset_continues_the_seeded_stream():
    a, b = KrangBalanceEnv(noise_std=(0.01, 0.0, 0.0, 0.0)), KrangBalanceEnv(noise_std=(0.01, 0.0, 0.0, 0.0))
    first_a, info_a = a.reset(seed=5)
    first_b, info_b = b.reset(seed=5)
    assert first_a.tobytes() == first_b.tobytes() and same_info(info_a, info_b)
    second_a, info_a = a.reset()
    second_b, info_b = b.reset()
    assert second_a.tobytes() == second_b.tobytes() and same_info(info_a, info_b)
    assert a.impulse == b.impulse
    assert not np.array_equal(first_a, second_a), "the unseeded reset must not restart the stream"
    # A seeded reset restarts it.
    again, _ = a.reset(seed=5)
    assert again.tobytes() == first_a.tobytes()


def test_unseeded_fresh_envs_differ():
    a, b = KrangBalanceEnv(), KrangBalanceEnv()
    oa, _ = a.reset()
    ob, _ = b.reset()
    assert not (np.array_equal(oa, ob) and a.impulse == b.impulse)


def test_reset_overrides_do_not_shift_the_random_stream():
    a, b = KrangBalanceEnv(), KrangBalanceEnv()
    a.reset(seed=11)
    b.reset(
        seed=11,
        options={"initial_state": [0.1, 0.0, 0.0, 0.0], "impulse": None, "params": KrangParams(body_mass=100.0)},
    )
    assert b.impulse is None and b.params.body_mass == 100.0
    oa, ia = a.reset()
    ob, ib = b.reset()
    assert oa.tobytes() == ob.tobytes() and same_info(ia, ib)
    assert a.impulse == b.impulse and a.params == b.params


# ----------------------------------------------------------------------------------------------
# One physics: the env and `simulate` agree bit for bit
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "env_kwargs, s0, impulse, duration, sim_kwargs",
    [
        ({}, [0.05, -0.1, 0.02, 0.03], (500.0, 0.3, 0.1), 1.0, {}),
        # A kick that saturates the current: both clip alike.
        ({}, [0.0, 0.0, 0.0, 0.0], (-9000.0, 0.05, 0.1), 1.0, {}),
        # 30 ms control period and a kick window off the control grid.
        ({"control_period": 0.03}, [0.03, 0.0, 0.0, 0.0], (700.0, 0.317, 0.0913), 1.5, {"control_period": 0.03}),
        # Fixed true parameters.
        (
            {"param_ranges": {"body_mass": (0.8, 1.2)}},
            [0.02, 0.1, 0.0, 0.0],
            (300.0, 0.11, 0.1),
            0.5,
            {"params": KrangParams(body_mass=110.0, com_height=0.3)},
        ),
        # No saturation.
        ({"max_current": None}, [0.1, 0.0, 0.0, 0.0], (-1500.0, 0.0131, 0.1), 0.5, {"max_current": None}),
    ],
)
def test_env_matches_simulate(env_kwargs, s0, impulse, duration, sim_kwargs):
    sim = krang_env.simulate(s0, duration, gains=K, impulse=impulse, **sim_kwargs)
    env = KrangBalanceEnv(**env_kwargs)
    options = {"initial_state": s0, "impulse": impulse}
    if "params" in sim_kwargs:
        options["params"] = sim_kwargs["params"]
    obs, info = env.reset(seed=0, options=options)
    assert env.impulse == impulse
    if "params" in sim_kwargs:
        assert env.params == sim_kwargs["params"]
    states, currents, forces = [info["state"]], [], []
    for _ in range(len(sim.currents)):
        obs, _, terminated, truncated, info = env.step(np.array([lqr_command(info["state"])]))
        assert not (terminated or truncated)
        states.append(info["state"])
        currents.append(info["current"])
        forces.append(info["force"])
    assert np.array_equal(np.array(states), sim.states)
    assert np.array_equal(np.array(currents), sim.currents)
    assert np.array_equal(np.array(forces), sim.forces)
    assert info["time"] == pytest.approx(sim.t[-1], abs=1e-12)
    assert np.count_nonzero(sim.forces) > 0, "the kick must fall inside the simulated window"
    if impulse[0] == -9000.0:
        assert np.max(np.abs(sim.currents)) == 50.0


# ----------------------------------------------------------------------------------------------
# Disturbances
# ----------------------------------------------------------------------------------------------


def test_default_episodes_have_one_kick():
    env = KrangBalanceEnv()
    signs = set()
    for seed in range(30):
        env.reset(seed=seed)
        kick = env.impulse
        assert kick is not None
        force, start, duration = kick
        assert abs(force) <= 2000.0
        assert 1.0 <= start <= 8.0
        assert duration == 0.1
        signs.add(np.sign(force))
    assert signs == {-1.0, 1.0}


@pytest.mark.parametrize("seed", [0, 1])
def test_force_acts_exactly_during_the_kick_window(seed):
    env = KrangBalanceEnv()
    obs, info = env.reset(seed=seed)
    force, start, duration = env.impulse
    period = 0.002
    forces = []
    k = 0
    while k * period < start + duration + 0.05:
        obs, _, terminated, _, info = env.step(lqr_action(obs))
        assert not terminated
        forces.append(info["force"])
        k += 1
    forces = np.array(forces)
    t0 = np.arange(len(forces)) * period
    overlaps = (t0 < start + duration) & (t0 + period > start)
    inside = (t0 >= start) & (t0 + period <= start + duration)
    assert np.array_equal(forces != 0.0, overlaps)
    assert np.allclose(forces[inside], force, rtol=1e-12)
    # The impulse delivered is force * duration.
    assert np.sum(forces) * period == pytest.approx(force * duration, rel=1e-9)


def test_no_kick_with_zero_probability():
    env = KrangBalanceEnv(kick_probability=0.0)
    for seed in range(10):
        env.reset(seed=seed)
        assert env.impulse is None
    obs, _ = env.reset(seed=0)
    for _ in range(5000):
        obs, _, terminated, _, info = env.step(lqr_action(obs))
        assert info["force"] == 0.0 and not terminated


def test_reset_option_impulse_none_removes_the_kick():
    env = KrangBalanceEnv()
    obs, _ = env.reset(seed=0, options={"impulse": None})
    assert env.impulse is None
    for _ in range(4500):
        obs, _, _, _, info = env.step(lqr_action(obs))
        assert info["force"] == 0.0
    env.reset()
    assert env.impulse is not None, "the override holds for one episode only"


def test_hard_kicks_variant_range():
    env = gym.make("KrangBalanceHardKicks-v0")
    for seed in range(20):
        env.reset(seed=seed)
        force, start, duration = env.unwrapped.impulse
        assert 2000.0 <= abs(force) <= 9000.0 and 1.0 <= start <= 8.0 and duration == 0.1


def phi_errors(env, seed, steps):
    obs, info = env.reset(seed=seed)
    errors, rest = [], []
    for _ in range(steps):
        errors.append(float(obs[0]) - info["state"][0])
        rest.append(np.array_equal(obs[1:], info["state"][1:].astype(np.float32)))
        obs, _, terminated, _, info = env.step(lqr_action(obs))
        assert not terminated
    return np.array(errors), all(rest)


@pytest.mark.parametrize(
    "make, std",
    [
        (lambda: KrangBalanceEnv(noise_std=(0.01, 0.0, 0.0, 0.0), kick_probability=0.0), 0.01),
        (lambda: gym.make("KrangBalanceNoisy-v0").unwrapped, math.radians(2.0)),
    ],
)
def test_phi_noise(make, std):
    errors, rest_exact = phi_errors(make(), seed=0, steps=3000)
    assert 0.9 * std < errors.std() < 1.1 * std
    assert abs(errors.mean()) < 0.1 * std
    assert rest_exact, "only phi is noisy"
    again, _ = phi_errors(make(), seed=0, steps=200)
    assert np.array_equal(again, errors[:200]), "the noise is reproducible per seed"
    other, _ = phi_errors(make(), seed=1, steps=200)
    assert not np.allclose(other, errors[:200])


@pytest.mark.parametrize(
    "make, bias",
    [
        (lambda: KrangBalanceEnv(phi_bias=0.03), 0.03),
        (lambda: gym.make("KrangBalanceBiased-v0").unwrapped, math.radians(2.0)),
    ],
)
def test_phi_bias(make, bias):
    env = make()
    obs, info = env.reset(seed=0)
    for _ in range(300):
        state = info["state"]
        assert obs[0] == np.float32(state[0] + bias)
        assert float(obs[0]) - state[0] == pytest.approx(bias, abs=1e-7)
        assert np.array_equal(obs[1:], state[1:].astype(np.float32))
        obs, _, _, _, info = env.step(lqr_action(obs))


def test_param_ranges_randomise_the_true_plant_per_episode():
    env = gym.make("KrangBalanceRandomized-v0").unwrapped
    nominal = KrangParams()
    drawn = {"body_mass": set(), "body_inertia": set(), "com_height": set()}
    env.reset(seed=0)
    for _ in range(10):
        params = env.params
        for field in KrangParams.fields:
            value, base = getattr(params, field), getattr(nominal, field)
            if field in drawn:
                assert 0.8 * base <= value <= 1.2 * base
                drawn[field].add(value)
            else:
                assert value == base
        env.reset()
    assert all(len(values) == 10 for values in drawn.values())
    fixed = KrangParams(body_mass=100.0, body_inertia=25.0)
    env.reset(options={"params": fixed})
    assert env.params == fixed
    env.reset()
    assert env.params != fixed


def test_nominal_plant_is_fixed_without_ranges():
    env = KrangBalanceEnv()
    for seed in range(3):
        env.reset(seed=seed)
        assert env.params == KrangParams()
    env.reset(options={"params": KrangParams(com_height=0.3)})
    assert env.params == KrangParams(com_height=0.3)


# ----------------------------------------------------------------------------------------------
# Reward and episode end
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("env_id", ["KrangBalance-v0", "KrangBalanceUnsaturated-v0", "KrangBalanceNoisy-v0"])
def test_reward_formula(env_id):
    env = gym.make(env_id, max_episode_steps=200)
    actions = np.random.default_rng(1).uniform(-80.0, 80.0, (1500, 1))
    obs, _ = env.reset(seed=0)
    rewards = []
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action.astype(np.float32))
        s, u = info["state"], info["current"]
        expected = 1.0 - min((float(s @ s) + u * u) / 2500.0, 1.0)
        assert 0.0 <= reward <= 1.0
        assert reward == pytest.approx(expected, abs=1e-12)
        rewards.append(reward)
        if terminated or truncated:
            env.reset()
    rewards = np.array(rewards)
    assert np.any(rewards == 0.0) and np.any(rewards > 0.5)


@pytest.mark.parametrize("command", [50.0, -50.0])
def test_falling_terminates(command):
    env = gym.make("KrangBalance-v0")
    env.reset(seed=0, options={"impulse": None})
    for _ in range(1, 2000):
        obs, reward, terminated, truncated, info = env.step(np.array([command], dtype=np.float32))
        phi = info["state"][0]
        if terminated:
            break
        assert abs(phi) <= 0.5
    assert terminated and not truncated
    assert abs(phi) > 0.5 and abs(obs[0]) > 0.5
    # A positive current drives the wheel toward +x and tips the body back.
    assert np.sign(phi) == -np.sign(command)
    assert 0.0 <= reward <= 1.0


def test_phi_limit_termination():
    env = KrangBalanceEnv(phi_limit=0.1, kick_probability=0.0)
    env.reset(seed=0, options={"initial_state": [0.0, 0.0, 0.0, 0.0]})
    for _ in range(1000):
        _, _, terminated, _, info = env.step(np.array([30.0]))
        assert terminated == (abs(info["state"][0]) > 0.1)
        if terminated:
            break
    assert terminated


def test_x_limit_termination():
    env = KrangBalanceEnv(x_limit=0.05, kick_probability=0.0)
    obs, info = env.reset(seed=0, options={"initial_state": [0.0, 0.0, 0.0, 0.5]})
    for _ in range(1000):
        obs, _, terminated, _, info = env.step(lqr_action(obs))
        phi, _, x, _ = info["state"]
        assert abs(phi) < 0.5
        assert terminated == (abs(x) > 0.05)
        if terminated:
            break
    assert terminated
    # Without the limit the same run goes on.
    env = KrangBalanceEnv(kick_probability=0.0)
    obs, _ = env.reset(seed=0, options={"initial_state": [0.0, 0.0, 0.0, 0.5]})
    for _ in range(500):
        obs, _, terminated, _, info = env.step(lqr_action(obs))
        assert not terminated
    assert abs(info["state"][2]) > 0.05


@pytest.mark.parametrize("command", [1e30, -1e30, 1e300])
def test_no_nan_reaches_the_user(command):
    # Without saturation an out-of-space command acts as if clipped to the action Box
    # (Gymnasium's convention), so even 1e300 A moves the plant by a finite amount.
    env = gym.make("KrangBalanceUnsaturated-v0")
    env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(np.array([command]))
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(info["state"]))
    assert np.all(np.isfinite(env.unwrapped.state))
    assert info["current"] == np.sign(command) * env.action_space.high[0]
    assert np.isfinite(reward) and 0.0 <= reward <= 1.0


# ----------------------------------------------------------------------------------------------
# Invalid input
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "action",
    [
        np.array([np.nan], dtype=np.float32),
        np.array([np.inf]),
        np.array([-np.inf]),
        None,
        np.zeros(2, dtype=np.float32),
        np.zeros((2, 1)),
        np.zeros((1, 1, 1)),
        np.array([]),
        "a",
        object(),
    ],
    ids=["nan", "inf", "-inf", "None", "shape2", "shape2x1", "shape1x1x1", "empty", "str", "object"],
)
def test_bad_action_raises_and_changes_nothing(action):
    env, twin = KrangBalanceEnv(), KrangBalanceEnv()
    obs, _ = env.reset(seed=0)
    twin.reset(seed=0)
    for _ in range(10):
        env.step(np.array([5.0], dtype=np.float32))
        twin.step(np.array([5.0], dtype=np.float32))
    before = env.state.copy()
    with pytest.raises((ValueError, TypeError)):
        env.step(action)
    assert np.array_equal(env.state, before)
    a = env.step(np.array([5.0], dtype=np.float32))
    b = twin.step(np.array([5.0], dtype=np.float32))
    assert a[0].tobytes() == b[0].tobytes() and a[1:4] == b[1:4] and same_info(a[4], b[4])


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"control_period": 0}, "control_period"),
        ({"control_period": -0.002}, "control_period"),
        ({"max_current": -1}, "max_current"),
        ({"max_current": 0.0}, "max_current"),
        ({"noise_std": (0.1,)}, "noise_std"),
        ({"noise_std": (-0.1, 0.0, 0.0, 0.0)}, "noise_std"),
        ({"noise_std": (math.nan, 0.0, 0.0, 0.0)}, "noise_std"),
        ({"kick_magnitude": (5, 1)}, "kick_magnitude"),
        ({"kick_magnitude": 5}, "kick_magnitude"),
        ({"kick_start": (5, 1)}, "kick_start"),
        ({"kick_probability": 1.5}, "kick_probability"),
        ({"kick_duration": -0.1}, "kick_duration"),
        ({"param_ranges": {"mass": (0.9, 1.1)}}, "param_ranges"),
        ({"param_ranges": {"body_mass": (1.2, 0.8)}}, "param_ranges"),
        ({"param_ranges": {"body_mass": (0.0, 1.1)}}, "param_ranges"),
        ({"param_ranges": [("body_mass", (0.9, 1.1))]}, "param_ranges"),
        ({"phi_limit": math.nan}, "phi_limit"),
        ({"phi_limit": -0.5}, "phi_limit"),
        ({"x_limit": 0.0}, "x_limit"),
        ({"phi_bias": math.inf}, "phi_bias"),
        ({"initial_state_range": (-0.1, 0.0, 0.0, 0.0)}, "initial_state_range"),
        ({"initial_state_range": (0.1, 0.0)}, "initial_state_range"),
        ({"max_substep": 0.0}, "max_substep"),
        ({"params": {"body_mass": 100.0}}, "params"),
        ({"render_mode": "ascii"}, "render_mode"),
        ({"bogus_argument": 1}, "bogus_argument"),
    ],
)
def test_bad_constructor_arguments_name_the_argument(kwargs, name):
    with pytest.raises((ValueError, TypeError)) as excinfo:
        KrangBalanceEnv(**kwargs)
    assert name in str(excinfo.value)


def test_bad_kwargs_through_gym_make():
    with pytest.raises((ValueError, TypeError), match="control_period"):
        gym.make("KrangBalance-v0", control_period=0)


@pytest.mark.parametrize(
    "options",
    [
        {"bogus": 1},
        {"initial_state": [0.0, 0.0, 0.0]},
        {"initial_state": np.zeros((2, 4))},
        {"initial_state": [np.nan, 0.0, 0.0, 0.0]},
        {"initial_state": [0.0, np.inf, 0.0, 0.0]},
        {"impulse": (100.0, 1.0)},
        {"impulse": 100.0},
        {"impulse": "abc"},
        {"impulse": (100.0, 1.0, -0.1)},
        {"impulse": (np.nan, 1.0, 0.1)},
        {"params": {"body_mass": 100.0}},
        {"reset_mask": np.array([False])},
        {"initial_state": [0.0, 0.0, 0.0, 0.0], "bogus": 1},
    ],
)
def test_bad_reset_options_raise_and_change_nothing(options):
    env, twin = KrangBalanceEnv(), KrangBalanceEnv()
    env.reset(seed=1)
    twin.reset(seed=1)
    for _ in range(5):
        env.step(np.array([10.0]))
        twin.step(np.array([10.0]))
    state, params, impulse = env.state.copy(), env.params, env.impulse
    with pytest.raises((ValueError, TypeError)):
        env.reset(seed=99, options=options)
    assert np.array_equal(env.state, state) and env.params == params and env.impulse == impulse
    # Neither the episode nor the random stream moved.
    a, b = env.step(np.array([10.0])), twin.step(np.array([10.0]))
    assert a[0].tobytes() == b[0].tobytes() and same_info(a[4], b[4])
    oa, ia = env.reset()
    ob, ib = twin.reset()
    assert oa.tobytes() == ob.tobytes() and same_info(ia, ib)


# ----------------------------------------------------------------------------------------------
# Rendering
# ----------------------------------------------------------------------------------------------


def test_rgb_array_rendering():
    env = gym.make("KrangBalance-v0", render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    assert isinstance(first, np.ndarray) and first.dtype == np.uint8
    assert first.ndim == 3 and first.shape[2] == 3 and first.shape[0] > 0 and first.shape[1] > 0
    for _ in range(100):
        env.step(np.array([50.0], dtype=np.float32))
    second = env.render()
    assert second.shape == first.shape and second.dtype == np.uint8
    assert not np.array_equal(first, second)
    env.close()


def test_render_without_mode_warns_and_returns_none():
    env = KrangBalanceEnv()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render"):
        assert env.render() is None


def test_human_rendering_is_headless():
    pytest.importorskip("pygame")
    env = KrangBalanceEnv(render_mode="human")
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.array([0.0]))
    assert env.render() is None
    env.close()
    env.close()
