"""The conventions of Gymnasium's and Stable-Baselines3's own test suites (env checker,
pickling, spec round trip, registration, vector envs in all autoreset modes, wrappers, SB3's
VecEnv contract), checked on every registered id and on the native and sync vector envs, and
the project's own: snapshots, copies, step order and threads."""

from __future__ import annotations

import copy
import pickle
import subprocess
import sys
import threading

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env, data_equivalence
from gymnasium.vector import AutoresetMode

import krang_env
from krang_env import KalmanBank, KalmanFilter, TaskConfig, simulate
from krang_env._core import rollout
from krang_env.control.kalman import KalmanObservationFilter
from krang_env.control.policies import LQGPolicy, LQRPolicy
from krang_env.envs import KrangBalanceEnv, KrangBalanceVectorEnv
from krang_env.envs.registration import VARIANTS

IDS = sorted(VARIANTS)
MODES = [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, AutoresetMode.DISABLED]


def actions(n: int, steps: int, seed: int = 0) -> np.ndarray:
    """Large seeded currents, so that episodes end and (auto)resets happen within ``steps``."""
    return np.random.default_rng(seed).uniform(-50.0, 50.0, size=(steps, n, 1)).astype(np.float32)


# ----------------------------------------------------------------------------------------------
# Gymnasium: env checker, pickling, spec JSON, registration
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("env_id", IDS)
def test_check_env_passes_with_its_data_reuse_check(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    check_env(env)


@pytest.mark.parametrize("env_id", IDS)
def test_a_pickled_env_continues_bit_identically(env_id):
    env = gym.make(env_id)
    env.reset(seed=5)
    for a in actions(1, 20)[:, 0]:
        env.step(a)
    # (copy.copy of a wrapper is Gymnasium's shallow copy; the env's own copy is tested below.)
    clones = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    for a in actions(1, 400, seed=1)[:, 0]:
        out = env.step(a)
        for clone in clones:
            assert data_equivalence(clone.step(a), out, exact=True)
        if out[2] or out[3]:
            obs = env.reset()
            for clone in clones:
                assert data_equivalence(clone.reset(), obs, exact=True)
    fresh = pickle.loads(pickle.dumps(gym.make(env_id)))
    assert data_equivalence(fresh.reset(seed=3), gym.make(env_id).reset(seed=3), exact=True)


def test_a_shallow_copy_does_not_share_the_native_batch():
    for env in (KrangBalanceEnv(), KrangBalanceVectorEnv(2)):
        env.reset(seed=0)
        step = np.full(env.action_space.shape, 50.0, np.float32)
        twin = copy.copy(env)
        before = env.get_state()
        twin.step(step)
        assert env.get_state() == before
        reference = copy.copy(env)
        assert data_equivalence(env.step(step), reference.step(step), exact=True)


@pytest.mark.parametrize("env_id", IDS)
def test_the_spec_survives_its_json_round_trip(env_id):
    spec = gym.spec(env_id)
    assert gym.envs.registration.EnvSpec.from_json(spec.to_json()) == spec


@pytest.mark.parametrize("env_id", IDS)
def test_registration_kwargs_and_limits(env_id):
    spec = gym.spec(env_id)
    assert spec.entry_point == "krang_env.envs:KrangBalanceEnv"
    assert spec.vector_entry_point == "krang_env.envs:KrangBalanceVectorEnv"
    assert gym.make(env_id).spec.max_episode_steps == spec.max_episode_steps
    # The module-qualified id imports the package first (as a spawned worker needs).
    assert gym.make(f"krang_env:{env_id}").spec.id == env_id


def test_minus_one_means_no_step_limit_everywhere():
    assert gym.make("KrangBalance-v0", max_episode_steps=-1).spec.max_episode_steps is None
    venv = gym.make_vec("KrangBalance-v0", num_envs=2, max_episode_steps=-1)
    assert venv.unwrapped.task_config.max_episode_steps is None
    sb3 = pytest.importorskip("krang_env.integrations.sb3")
    assert sb3.KrangVecEnv(2, max_episode_steps=-1).task_config.max_episode_steps is None
    with pytest.raises(ValueError, match="max_episode_steps"):
        KrangBalanceVectorEnv(2, max_episode_steps=-2)


def test_check_env_passes_without_pygame_and_is_silent():
    # A plain install: pygame cannot be imported, so the env declares no "human" mode.
    code = (
        "import sys; sys.modules['pygame'] = None\n"
        "import gymnasium as gym, krang_env\n"
        "from gymnasium.utils.env_checker import check_env\n"
        "env = gym.make('KrangBalance-v0')\n"
        "assert env.metadata['render_modes'] == ['rgb_array'], env.metadata\n"
        "check_env(env)\n"
        "from gymnasium.error import DependencyNotInstalled\n"
        "try:\n"
        "    krang_env.envs.KrangBalanceEnv(render_mode='human')\n"
        "except DependencyNotInstalled as e:\n"
        "    assert 'krang-env[human]' in str(e)\n"
        "else:\n"
        "    raise AssertionError('human mode without pygame')\n"
    )
    env = {"PATH": "/usr/bin:/bin", "PYTHONWARNINGS": "ignore::DeprecationWarning"}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "XDG_RUNTIME_DIR" not in done.stderr + done.stdout
    assert "pygame" not in done.stderr


# ----------------------------------------------------------------------------------------------
# Step order and snapshots
# ----------------------------------------------------------------------------------------------


def test_stepping_before_reset_or_after_the_end_raises():
    env = KrangBalanceEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(1, np.float32))
    env.reset(seed=0, options={"initial_state": [0.45, 5.0, 0.0, 0.0]})
    terminated = False
    while not terminated:
        _, _, terminated, _, info = env.step(np.zeros(1, np.float32))
    time = info["time"]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(1, np.float32))
    assert env.unwrapped._batch.last_info(0)["time"] == time
    for mode in MODES:
        venv = KrangBalanceVectorEnv(2, autoreset_mode=mode)
        with pytest.raises(RuntimeError, match="reset"):
            venv.step(np.zeros((2, 1), np.float32))


@pytest.mark.parametrize("mode", MODES)
def test_vector_env_snapshot_restores_bit_identically(mode):
    n = 3
    venv = gym.make_vec("KrangBalanceNoisy-v0", num_envs=n, autoreset_mode=mode, kick_start=[0.0, 0.2])
    venv.reset(seed=11)
    plan = actions(n, 700, seed=2)
    for a in plan[:100]:
        venv.step(a)
    state = pickle.loads(pickle.dumps(venv.unwrapped.get_state()))
    reference = [venv.step(a) for a in plan[100:]]
    restored = gym.make_vec("KrangBalanceNoisy-v0", num_envs=n, autoreset_mode=mode, kick_start=[0.0, 0.2])
    restored.unwrapped.set_state(state)
    for a, expected in zip(plan[100:], reference):
        assert data_equivalence(restored.step(a), expected, exact=True)
    assert any(out[2].any() for out in reference), "no episode ended: the test would miss resets"


def test_single_env_snapshot_restores_both_random_streams():
    env = KrangBalanceEnv(noise_std=[0.01, 0.01, 0.0, 0.0], param_ranges={"body_mass": [0.5, 1.5]})
    env.reset(seed=4)
    env.step(np.ones(1, np.float32))
    state = env.get_state()
    later = [env.step(np.full(1, 2.0, np.float32)) for _ in range(50)] + [env.reset(), env.np_random.random()]
    other = KrangBalanceEnv(noise_std=[0.01, 0.01, 0.0, 0.0], param_ranges={"body_mass": [0.5, 1.5]})
    other.set_state(state)
    again = [other.step(np.full(1, 2.0, np.float32)) for _ in range(50)] + [other.reset(), other.np_random.random()]
    assert data_equivalence(later, again, exact=True)


def test_corrupt_or_foreign_snapshots_are_refused_and_change_nothing():
    env = KrangBalanceEnv()
    env.reset(seed=1)
    env.step(np.ones(1, np.float32))
    good = env.get_state()
    native = good["native"]
    vec_state = KrangBalanceVectorEnv(2).get_state()
    bad = [
        None,
        {},
        {**good, "version": 99},
        {**good, "kind": "KrangBalanceVectorEnv"},
        {**good, "native": native[:-1]},
        {**good, "native": native[:40] + bytes([native[40] ^ 1]) + native[41:]},
        {**good, "native": "text"},
        {**good, "needs_reset": "no"},
        {**good, "np_random": {"bit_generator": {"bit_generator": "Nope"}}},
        {**vec_state, "kind": "KrangBalanceEnv"},
    ]
    before = pickle.dumps(env.get_state())
    for state in bad:
        with pytest.raises(ValueError):
            env.set_state(state)
        assert pickle.dumps(env.get_state()) == before
    with pytest.raises(ValueError, match="3"):
        KrangBalanceVectorEnv(3).set_state(KrangBalanceVectorEnv(2).get_state())


@pytest.mark.parametrize(
    "other", [{"control_period": 0.01}, {"max_current": 30.0}, {"noise_std": (0.01, 0.0, 0.0, 0.0)}, {"phi_bias": 0.01}]
)
def test_a_snapshot_of_another_task_is_refused(other):
    """A snapshot restored into an env of another task (period, limit, noise, bias) would make
    its clock jump and its physics change; it names the task mismatch and changes nothing."""
    source = KrangBalanceEnv(**other)
    source.reset(seed=2)
    source.step(np.ones(1, np.float32))
    env = KrangBalanceEnv()
    env.reset(seed=1)
    before = pickle.dumps(env.get_state())
    with pytest.raises(ValueError, match="another task"):
        env.set_state(source.get_state())
    assert pickle.dumps(env.get_state()) == before
    venv = KrangBalanceVectorEnv(2)
    with pytest.raises(ValueError, match="another task"):
        venv.set_state(KrangBalanceVectorEnv(2, **other).get_state())


def test_a_rejected_snapshot_does_not_touch_numpys_global_generator():
    env = KrangBalanceEnv()
    env.reset(seed=1)
    good = env.get_state()
    # A snapshot naming np.random.seed as its bit generator used to call it.
    bad = {**good, "np_random": {"bit_generator": {"bit_generator": "seed"}, "seed": None}}
    np.random.seed(123)
    expected = np.random.random()
    np.random.seed(123)
    with pytest.raises(ValueError, match="bit generator"):
        env.set_state(bad)
    assert np.random.random() == expected


def test_native_objects_pickle_and_continue():
    config = TaskConfig(noise_std=[0.01, 0, 0, 0], param_ranges={"com_height": [0.9, 1.1]})
    assert pickle.loads(pickle.dumps(config)) == config == copy.deepcopy(config)
    kf = KalmanFilter()
    kf.step([0.1, 0.0])
    kf2 = pickle.loads(pickle.dumps(kf))
    assert data_equivalence(kf.step([0.2, 0.1]), kf2.step([0.2, 0.1]), exact=True)
    bank = KalmanBank(2)
    bank.track(np.ones((2, 2)), [True, True])
    bank2 = copy.deepcopy(bank)
    assert data_equivalence(bank.track(np.zeros((2, 2)), [False] * 2), bank2.track(np.zeros((2, 2)), [False] * 2))
    with pytest.raises(ValueError, match="covariance"):
        kf.__setstate__(([0.0, 0.0], [[1.0, 2.0], [3.0, 1.0]]))
    sim = simulate([0.1, 0, 0, 0], 0.05)
    sim2 = pickle.loads(pickle.dumps(sim))
    assert data_equivalence((sim.t, sim.states, sim.currents), (sim2.t, sim2.states, sim2.currents), exact=True)
    result = rollout(np.array([-200.0, -40, -2, -10]), np.zeros((2, 4)), 20, config, seed=3)
    result2 = copy.deepcopy(result)
    assert np.array_equal(result.states, result2.states) and np.array_equal(result.cost, result2.cost)
    with pytest.raises(ValueError, match="Simulation"):
        krang_env._core._simulation_from_parts(sim.t, sim.states[:-1], sim.currents, sim.forces, False)


def test_an_lqg_policy_pickles_after_predict_and_continues():
    policy = LQGPolicy()
    obs = np.random.default_rng(0).normal(0.0, 0.05, size=(30, 3, 4))
    policy.predict(obs[0])
    clone = pickle.loads(pickle.dumps(policy))
    for o in obs[1:]:
        assert np.array_equal(policy.predict(o)[0], clone.predict(o)[0])


# ----------------------------------------------------------------------------------------------
# Vector envs: native against sync, every id, every autoreset mode; wrappers
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("env_id", IDS)
def test_native_and_sync_vector_envs_agree(env_id, mode):
    n, steps = 3, 150
    native = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", autoreset_mode=mode)
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode})
    assert native.single_action_space == sync.single_action_space
    assert data_equivalence(native.reset(seed=7), sync.reset(seed=7), exact=True)
    for a in actions(n, steps, seed=3):
        out_native, out_sync = native.step(a), sync.step(a)
        assert data_equivalence(out_native[:4], out_sync[:4], exact=True)
        done = out_native[2] | out_native[3]
        if mode == AutoresetMode.DISABLED and done.any():
            options = {"reset_mask": done}
            assert data_equivalence(native.reset(options=options)[0], sync.reset(options=options)[0], exact=True)


@pytest.mark.parametrize(
    "bad, error",
    [("abc", TypeError), (None, TypeError), (np.zeros((3, 1), complex), TypeError), (np.zeros((2, 1)), ValueError)],
)
def test_native_vector_env_raises_what_sync_raises(bad, error):
    for mode in ("vector_entry_point", "sync"):
        venv = gym.make_vec("KrangBalance-v0", num_envs=3, vectorization_mode=mode)
        venv.reset(seed=0)
        with pytest.raises((error, AssertionError) if mode == "sync" else error):
            venv.step(bad)
    native = gym.make_vec("KrangBalance-v0", num_envs=3, autoreset_mode=AutoresetMode.DISABLED)
    native.reset(seed=0)
    with pytest.raises(TypeError, match="reset_mask"):
        native.reset(options={"reset_mask": np.array([1, 0, 1])})


def test_out_of_space_actions_act_as_if_clipped():
    for env_id, limit in [("KrangBalanceUnsaturated-v0", 200.0), ("KrangBalance-v0", 50.0)]:
        env, twin = gym.make(env_id), gym.make(env_id)
        env.reset(seed=0), twin.reset(seed=0)
        assert env.action_space.high[0] == limit
        a = env.step(np.array([300.0 * limit]))
        b = twin.step(np.clip(np.array([300.0 * limit]), -limit, limit))
        assert data_equivalence(a, b, exact=True)
        assert a[4]["current"] == limit


def test_gymnasium_wrappers_work_on_the_native_vector_env():
    venv = gym.make_vec("KrangBalance-v0", num_envs=4)
    venv = gym.wrappers.vector.RecordEpisodeStatistics(gym.wrappers.vector.NormalizeObservation(venv))
    venv = gym.wrappers.vector.ClipAction(venv)
    venv.reset(seed=0)
    for a in actions(4, 20):
        obs, *_ = venv.step(a * 10.0)
        assert obs.shape == (4, 4) and np.all(np.isfinite(obs))


# ----------------------------------------------------------------------------------------------
# Threads
# ----------------------------------------------------------------------------------------------


def run_threads(target, count: int = 4) -> list[BaseException]:
    errors: list[BaseException] = []

    def guarded():
        try:
            target()
        except BaseException as error:  # noqa: B036 - reported to the test
            errors.append(error)

    threads = [threading.Thread(target=guarded) for _ in range(count)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    return errors


def test_threads_stepping_one_vector_env_take_turns():
    n, per_thread, threads = 512, 25, 4
    venv = KrangBalanceVectorEnv(n, kick_probability=0.0)
    twin = KrangBalanceVectorEnv(n, kick_probability=0.0)
    venv.reset(seed=0), twin.reset(seed=0)
    zeros = np.zeros((n, 1), np.float32)
    errors = run_threads(lambda: [venv.step(zeros) for _ in range(per_thread)], threads)
    assert errors == []
    for _ in range(per_thread * threads):
        twin.step(zeros)
    assert data_equivalence(venv.get_state()["native"], twin.get_state()["native"])


def test_threads_stepping_one_sb3_env_and_sharing_one_lqg_policy():
    sb3 = pytest.importorskip("krang_env.integrations.sb3")
    env = sb3.KrangVecEnv(256, seed=0)
    env.reset()
    zeros = np.zeros((256, 1), np.float32)
    assert run_threads(lambda: [env.step(zeros) for _ in range(20)]) == []
    policy = LQGPolicy()
    obs = [np.zeros((k, 4)) for k in (1, 7, 3, 5)]
    assert run_threads(lambda: [policy.predict(o) for _ in range(50) for o in obs]) == []


def test_a_copy_made_while_the_lock_is_held_gets_a_fresh_lock_of_its_kind():
    """Every class that takes turns under a lock: a pickled or deep-copied object, even one
    copied while a thread holds its lock, starts with an unheld lock of its own, re-entrant
    where the original's is."""
    sb3 = pytest.importorskip("krang_env.integrations.sb3")
    for obj in (KrangBalanceVectorEnv(2), KalmanObservationFilter(0.002), sb3.KrangVecEnv(2)):
        with obj._lock:
            clones = [pickle.loads(pickle.dumps(obj)), copy.deepcopy(obj)]
        for clone in clones:
            assert type(clone._lock) is type(obj._lock) and clone._lock is not obj._lock
            assert clone._lock.acquire(blocking=False)
            clone._lock.release()
    assert type(sb3.KrangVecEnv(1)._lock) is type(threading.RLock())


# ----------------------------------------------------------------------------------------------
# Stable-Baselines3's VecEnv contract (after its test_vec_envs.py)
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("env_id", IDS)
def test_sb3_vec_env_matches_dummy_vec_env(env_id):
    sb3 = pytest.importorskip("krang_env.integrations.sb3")
    from stable_baselines3.common.vec_env import DummyVecEnv

    n = 3
    ours = sb3.KrangVecEnv(n, env_id)
    dummy = DummyVecEnv([lambda: gym.make(env_id)] * n)
    ours.seed(5), dummy.seed(5)
    assert np.array_equal(ours.reset(), dummy.reset())
    for a in actions(n, 200, seed=4):
        o1, r1, d1, i1 = ours.step(a)
        o2, r2, d2, i2 = dummy.step(a)
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and np.array_equal(d1, d2)
        for x, y in zip(i1, i2):
            if "terminal_observation" in y:
                assert np.array_equal(x["terminal_observation"], y["terminal_observation"])
            assert x["TimeLimit.truncated"] == y.get("TimeLimit.truncated", False)
    clone = pickle.loads(pickle.dumps(ours))
    a = actions(n, 1, seed=9)[0]
    assert data_equivalence(ours.step(a)[:3], clone.step(a)[:3], exact=True)
    ours.set_attr("current_step", 12)
    assert ours.get_attr("current_step") == [12] * n
    assert ours.env_method("get_wrapper_attr", "current_step", indices=[0]) == [12]


def test_sb3_wrappers_and_evaluate_policy():
    sb3 = pytest.importorskip("krang_env.integrations.sb3")
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import VecFrameStack, VecNormalize

    env = VecFrameStack(VecNormalize(sb3.KrangVecEnv(2, seed=0)), n_stack=3)
    obs = env.reset()
    assert obs.shape == (2, 12)
    env.step(np.zeros((2, 1), np.float32))
    mean, _ = evaluate_policy(LQRPolicy(), sb3.KrangVecEnv(2, seed=1, max_episode_steps=50), n_eval_episodes=2)
    assert mean == pytest.approx(50.0, abs=1.0)


def test_sb3_seeds_are_checked_by_the_package():
    sb3 = pytest.importorskip("krang_env.integrations.sb3")
    env = sb3.KrangVecEnv(4)
    for seed in (-1, 2**64 - 3, 2**64, 1.5, "1", True):
        with pytest.raises(ValueError, match="seed"):
            env.seed(seed)
    assert env.seed(np.uint64(2**64 - 4)) == [2**64 - 4 + i for i in range(4)]


def test_the_module_qualified_id_works_in_spawned_workers():
    pytest.importorskip("krang_env.integrations.sb3")
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    env = make_vec_env(
        "krang_env:KrangBalance-v0", 2, seed=0, vec_env_cls=SubprocVecEnv, vec_env_kwargs={"start_method": "spawn"}
    )
    try:
        obs = env.reset()
        assert obs.shape == (2, 4)
        env.step(np.zeros((2, 1), np.float32))
    finally:
        env.close()
