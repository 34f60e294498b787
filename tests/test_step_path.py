"""The step path's numerics and conventions: divergence, subnormal states, Gymnasium seeding
reproduced in Rust, `np_random_seed`, fresh info data per call and `copy=False`."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils import seeding
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import krang_env
from krang_env._core import Batch
from krang_env.envs import KrangBalanceEnv, KrangBalanceVectorEnv
from krang_env.envs.task import make_task_config, native_seed

K = np.array([-225.8715, -70.5301, 0.0, -7.8310])
INFO_KEYS = ("state", "current", "force", "time", "diverged")

# ----------------------------------------------------------------------------------------------
# Gymnasium seeds, reproduced in Rust
# ----------------------------------------------------------------------------------------------


def _numpy_native_seed(seed: int) -> int:
    return native_seed(seeding.np_random(seed)[0])


def test_gymnasium_seeding_in_rust_matches_numpy_bit_for_bit():
    """Batch.seed_gymnasium(s) gives each env the native seed NumPy's SeedSequence and PCG64
    draw for s, over many seeds: small, at the 32-bit word edges, and random 64-bit ones."""
    rng = np.random.default_rng(2024)
    seeds = [0, 1, 2, 41, 42, 2**31 - 1, 2**31, 2**32 - 1, 2**32, 2**32 + 1, 2**63 - 1, 2**63, 2**64 - 1]
    seeds += list(range(100, 400))
    seeds += [int(s) for s in rng.integers(0, 2**64, size=1500, dtype=np.uint64)]
    seeds += [int(s) for s in rng.integers(0, 2**32, size=500, dtype=np.uint64)]
    n = len(seeds)
    # Wide starting ranges and noise: the reset's draws tell the streams apart.
    config = make_task_config(initial_state_range=(0.3, 1.0, 1.0, 1.0), noise_std=(0.1, 0.1, 0.1, 0.1))
    rust, numpy = Batch(config, n), Batch(config, n)
    rust.seed_gymnasium(np.array(seeds, dtype=np.uint64))
    numpy.seed([(i, _numpy_native_seed(s)) for i, s in enumerate(seeds)])
    a, b = rust.reset(), numpy.reset()
    assert a[0].tobytes() == b[0].tobytes()
    assert a[1][0].tobytes() == b[1][0].tobytes()
    assert len({row.tobytes() for row in a[0]}) == n, "every seed must give its own stream"


def test_seed_gymnasium_checks_lengths_before_any_change():
    batch = Batch(make_task_config(), 3)
    batch.seed_gymnasium(np.array([1, 2, 3], dtype=np.uint64))
    before = batch.reset()[0]
    with pytest.raises(ValueError, match="seed"):
        batch.seed_gymnasium(np.array([1, 2], dtype=np.uint64))
    with pytest.raises(ValueError, match="reset_mask"):
        batch.seed_gymnasium(np.array([7, 8, 9], dtype=np.uint64), mask=np.array([True, False]))
    batch.seed_gymnasium(np.array([1, 2, 3], dtype=np.uint64))
    assert batch.reset()[0].tobytes() == before.tobytes()


@pytest.mark.parametrize("seed", [0, 123, 2**64 - 3])
def test_vector_env_reset_seed_matches_single_envs_for_any_int_seed(seed):
    """Up to the last seed whose env seeds all fit 64 bits, env i is the single env of s + i."""
    n = 3
    venv = KrangBalanceVectorEnv(n, noise_std=(0.01, 0.0, 0.0, 0.0))
    obs, infos = venv.reset(seed=seed)
    for i in range(n):
        o, info = KrangBalanceEnv(noise_std=(0.01, 0.0, 0.0, 0.0)).reset(seed=seed + i)
        assert obs[i].tobytes() == o.tobytes()
        assert infos["state"][i].tobytes() == info["state"].tobytes()
    assert venv.np_random_seed == tuple(seed + i for i in range(n))


@pytest.mark.parametrize("seed", [2**64 - 2, 2**64 + 5, 10**30])
def test_vector_env_refuses_seeds_whose_env_seeds_would_pass_64_bits(seed):
    venv = KrangBalanceVectorEnv(3)
    venv.reset(seed=0)
    before = venv.get_state()
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=seed)
    assert venv.np_random_seed == (0, 1, 2)
    assert venv.get_state()["native"] == before["native"]


def test_np_random_seed_is_the_per_env_tuple_and_follows_seed_lists():
    n = 4
    native = KrangBalanceVectorEnv(n)
    sync = SyncVectorEnv([lambda: KrangBalanceEnv() for _ in range(n)])
    native.reset(seed=42)
    sync.reset(seed=42)
    assert native.np_random_seed == sync.np_random_seed == (42, 43, 44, 45)
    native.reset(seed=[5, 9, 11, 2])
    sync.reset(seed=[5, 9, 11, 2])
    assert native.np_random_seed == sync.np_random_seed == (5, 9, 11, 2)
    # A masked, seeded reset reseeds (and reports) only the masked envs.
    mask = np.array([False, True, False, True])
    native = KrangBalanceVectorEnv(n, autoreset_mode="Disabled")
    native.reset(seed=[5, 9, 11, 2])
    native.reset(seed=100, options={"reset_mask": mask})
    assert native.np_random_seed == (5, 101, 11, 103)
    # A plain reset keeps the seeds.
    native.reset()
    assert native.np_random_seed == (5, 101, 11, 103)


def test_unseeded_envs_get_seeds_that_reproduce_them():
    n = 3
    venv = KrangBalanceVectorEnv(n, noise_std=(0.01, 0.0, 0.0, 0.0))
    obs, _ = venv.reset()
    seeds = venv.np_random_seed
    assert len(seeds) == n and all(isinstance(s, int) and s >= 0 for s in seeds)
    again, _ = KrangBalanceVectorEnv(n, noise_std=(0.01, 0.0, 0.0, 0.0)).reset(seed=list(seeds))
    assert again.tobytes() == obs.tobytes()
    # Read before any reset, as Gymnasium's Env.np_random_seed: the next plain reset keeps it.
    fresh = KrangBalanceVectorEnv(n, noise_std=(0.01, 0.0, 0.0, 0.0))
    seeds = fresh.np_random_seed
    obs, _ = fresh.reset()
    again, _ = KrangBalanceVectorEnv(n, noise_std=(0.01, 0.0, 0.0, 0.0)).reset(seed=list(seeds))
    assert again.tobytes() == obs.tobytes()


@pytest.mark.parametrize("seed", [-1, [1, 2], [1, -2, 3], [1, 2.0, 3], True])
def test_bad_seeds_raise_and_change_nothing(seed):
    venv = KrangBalanceVectorEnv(3)
    venv.reset(seed=7)
    before = venv.np_random_seed
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=seed)
    assert venv.np_random_seed == before


# ----------------------------------------------------------------------------------------------
# Info dicts: new data on every call; copy=False reuses documented buffers
# ----------------------------------------------------------------------------------------------


def test_every_info_array_and_mask_is_new_on_every_call():
    n = 3
    venv = KrangBalanceVectorEnv(n)
    _, reset_infos = venv.reset(seed=0)
    actions = np.zeros((n, 1), np.float32)
    first = venv.step(actions)
    second = venv.step(actions)
    arrays = [first[0], first[1], first[2], first[3]]
    arrays += [first[4][k] for k in first[4]] + [reset_infos[k] for k in reset_infos]
    later = [second[0], second[1], second[2], second[3]] + [second[4][k] for k in second[4]]
    ids = [id(a) for a in arrays]
    assert len(set(ids)) == len(ids), "no two keys share an array"
    assert not set(ids) & {id(a) for a in later}, "no array is handed out twice"
    for key in INFO_KEYS:
        assert first[4][f"_{key}"].all() and first[4][f"_{key}"].flags.writeable


def test_copy_false_returns_the_same_buffers_overwritten_by_the_next_step():
    n = 5
    shared = KrangBalanceVectorEnv(n, copy=False, noise_std=(0.01, 0.0, 0.0, 0.0))
    fresh = KrangBalanceVectorEnv(n, noise_std=(0.01, 0.0, 0.0, 0.0))
    assert shared.copy is False and fresh.copy is True
    shared.reset(seed=3)
    fresh.reset(seed=3)
    rng = np.random.default_rng(0)
    previous = None
    for _ in range(60):
        actions = rng.uniform(-50, 50, (n, 1)).astype(np.float32)
        a = shared.step(actions)
        b = fresh.step(actions)
        # The same values as with copies...
        for x, y in zip(a[:4], b[:4]):
            assert x.tobytes() == y.tobytes()
        for key in INFO_KEYS:
            assert a[4][key].tobytes() == b[4][key].tobytes()
            assert np.array_equal(a[4][f"_{key}"], b[4][f"_{key}"])
            assert not a[4][f"_{key}"].flags.writeable
        # ...in the very same arrays every step.
        if previous is not None:
            assert all(x is y for x, y in zip(a[:4], previous[:4]))
            assert all(a[4][k] is previous[4][k] for k in a[4])
        previous = a


def test_copy_false_through_make_vec():
    venv = gym.make_vec("KrangBalance-v0", num_envs=2, copy=False)
    assert venv.copy is False
    venv.reset(seed=0)
    a = venv.step(np.zeros((2, 1), np.float32))[0]
    b = venv.step(np.zeros((2, 1), np.float32))[0]
    assert a is b


# ----------------------------------------------------------------------------------------------
# Divergence
# ----------------------------------------------------------------------------------------------


# No accepted env input reaches a divergence any more (states, plants, kicks and periods are
# range-checked, and unsaturated commands act as if clipped to the action space); the
# divergence itself is tested on the batch in Rust (`batch.rs`) and below through `rollout`,
# whose gains are not bounded. The envs' side: absurd commands stay finite and undiverged.


@pytest.mark.parametrize("current", [1e36, 1e300])
def test_single_env_absurd_unsaturated_commands_act_as_clipped_and_stay_finite(current):
    env = KrangBalanceEnv(max_current=None, kick_probability=0.0)
    clipped = KrangBalanceEnv(max_current=None, kick_probability=0.0)
    env.reset(seed=0)
    clipped.reset(seed=0)
    high = float(env.action_space.high[0])
    a = env.step(np.array([current]))
    b = clipped.step(np.array([high]))
    assert data_equivalence(a, b, exact=True)
    obs, _, _, _, info = a
    assert info["diverged"] is False
    assert obs.dtype == np.float32 and np.all(np.isfinite(obs))


def test_a_normal_fall_is_not_a_divergence():
    env = KrangBalanceEnv(kick_probability=0.0)
    env.reset(seed=0, options={"initial_state": [0.45, 2.0, 0.0, 0.0]})
    for _ in range(100):
        _, reward, terminated, _, info = env.step(np.zeros(1, np.float32))
        if terminated:
            break
    assert terminated and not info["diverged"] and reward > 0.0


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_vector_env_reports_diverged_per_env_like_sync_vector_env(mode):
    n = 4
    kwargs = {"max_current": None, "kick_probability": 0.0}
    native = KrangBalanceVectorEnv(n, autoreset_mode=mode, **kwargs)
    sync = SyncVectorEnv([lambda: KrangBalanceEnv(**kwargs) for _ in range(n)], autoreset_mode=mode)
    assert data_equivalence(native.reset(seed=1), sync.reset(seed=1), exact=True)
    actions = np.array([[0.0], [1e36], [5.0], [-1e300]])
    a, b = native.step(actions), sync.step(actions)
    assert data_equivalence(a, b, exact=True)
    obs, _, _, _, infos = a
    assert np.all(np.isfinite(obs)) and obs.dtype == np.float32
    assert infos["diverged"].dtype == np.bool_ and not infos["diverged"].any() and infos["_diverged"].all()


def test_sb3_vec_env_reports_diverged_in_each_info():
    pytest.importorskip("stable_baselines3")
    from krang_env.integrations.sb3 import KrangVecEnv

    env = KrangVecEnv(2, max_current=None, kick_probability=0.0, seed=0)
    env.reset()
    obs, _, _, infos = env.step(np.array([[1e36], [0.0]], np.float32))
    assert [info["diverged"] for info in infos] == [False, False]
    assert np.all(np.isfinite(obs))


def test_rollout_reports_a_diverged_env_as_fallen_without_nan():
    gains = np.array([[-1e300, 0.0, 0.0, 0.0], K])
    result = krang_env.rollout(gains, np.array([[0.1, 0, 0, 0], [0.1, 0, 0, 0]]), 50, max_current=None)
    assert result.fell.tolist() == [True, False]
    assert result.fall_step[0] == 1
    for column in (result.states, result.measured, result.estimated, result.currents, result.cost):
        assert np.all(np.isfinite(column))


# ----------------------------------------------------------------------------------------------
# Subnormal states: flushed identically on every path
# ----------------------------------------------------------------------------------------------

TINY_STARTS = [
    [1e-310, -3e-310, 2e-309, -1e-308],  # subnormal from the start
    [3e-79, -2e-79, 5e-79, 1e-79],  # normal, decaying through the flush threshold
    [1e-300, 0.0, 1e-200, -1e-150],
]


@pytest.mark.parametrize("start", TINY_STARTS)
def test_tiny_states_stay_bit_identical_across_paths(start):
    """Single env, vector env, SB3-style batch step, rollout and simulate agree bit for bit
    from states near and below the subnormal range, and decay to exact zeros."""
    steps, n = 40, 9
    config = {"kick_probability": 0.0, "max_current": 50.0}
    single = KrangBalanceEnv(**config)
    single.reset(seed=0, options={"initial_state": start})
    venv = KrangBalanceVectorEnv(n, autoreset_mode="Disabled", **config)
    venv.reset(seed=0, options={"initial_state": np.tile(start, (n, 1))})
    singles = [single.state.copy()]
    for _ in range(steps):
        action = np.array([-(K @ single.state)], np.float32)
        _, _, _, _, info = single.step(action)
        singles.append(info["state"])
        _, _, _, _, vinfo = venv.step(np.tile(action, (n, 1)))
        assert np.all(vinfo["state"] == vinfo["state"][4])
        assert vinfo["state"][4].tobytes() == info["state"].tobytes()
    # Rollout and simulate apply u = -K s to the true state (exact sensors).
    r = krang_env.rollout(K, np.tile(start, (n, 1)), steps, kick_probability=0.0)
    sim = krang_env.simulate(start, steps * 0.002, gains=K)
    assert r.states[0].tobytes() == r.states[4].tobytes()
    assert r.states[4].tobytes() == sim.states.tobytes()
    # No component is ever left between zero and the flush threshold; a subnormal start is
    # flushed to exact zeros by the first period.
    for states in (sim.states[1:], np.array(singles[1:])):
        magnitude = np.abs(states)
        assert np.all((magnitude == 0.0) | (magnitude >= 1e-80))
    if max(abs(v) for v in start) < 1e-300:
        assert np.all(sim.states[1:] == 0.0) and np.all(np.array(singles[1:]) == 0.0)
