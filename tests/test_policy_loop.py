"""The one policy loop (krang_env.policy_loop): it steps exactly as the two loops it replaced,
the evaluation harness's and the robustness searches', and refuses bad actions."""

from __future__ import annotations

import numpy as np
import pytest

from krang_env.control.kalman import KalmanObservationFilter
from krang_env.control.policies import GainPolicy, LQGPolicy, LQRPolicy
from krang_env.evaluation.scenarios import get
from krang_env.policy_loop import checked_actions, run_policy
from krang_env.studies.comparison import robustness


def replaced_harness_loop(actor, env, obs, steps, kalman, update):
    """The loop ``krang_env.evaluation.harness`` had of its own, kept as the reference."""
    episodes = env.num_envs
    alive = np.ones(episodes, dtype=bool)
    fell = np.zeros(episodes, dtype=bool)
    episode_start = np.ones(episodes, dtype=bool)
    state = None
    for _ in range(steps):
        seen = np.array(obs, dtype=np.float32)
        seen[~alive] = 0.0
        if kalman is not None:
            seen = kalman(seen.astype(np.float64), episode_start).astype(np.float32)
        actions, state = actor.predict(seen, state=state, episode_start=episode_start, deterministic=True)
        obs, _, terminated, truncated, info = env.step(checked_actions(actions, episodes))
        update(alive, info)
        fell |= terminated & alive
        alive &= ~(terminated | truncated)
        episode_start = np.zeros(episodes, dtype=bool)
        if not alive.any():
            break
    return fell


def replaced_robustness_loop(policy, env, obs, steps):
    """The loop ``krang_env.studies.comparison.robustness`` had of its own, kept as the reference."""
    n = env.num_envs
    alive = np.ones(n, dtype=bool)
    fell = np.zeros(n, dtype=bool)
    start = np.ones(n, dtype=bool)
    state = None
    states, currents = [], []
    for _ in range(steps):
        seen = np.array(obs, dtype=np.float32)
        seen[~alive] = 0.0
        actions, state = policy.predict(seen, state=state, episode_start=start, deterministic=True)
        obs, _, terminated, truncated, info = env.step(np.asarray(actions, dtype=np.float32).reshape(n, 1))
        states.append(np.array(info["state"], dtype=np.float64))
        currents.append(np.array(info["current"], dtype=np.float64))
        fell |= terminated & alive
        alive &= ~(terminated | truncated)
        start = np.zeros(n, dtype=bool)
        if not alive.any():
            break
    return fell, states, currents


class Recorder:
    """Every period's ``alive`` and info arrays, copied."""

    def __init__(self):
        self.rows = []

    def __call__(self, alive, info):
        self.rows.append((alive.copy(), *(np.array(info[key]) for key in ("state", "current", "time"))))


def _scenario_run(loop, name: str, policy, episodes: int = 6):
    scenario = get(name)
    env = scenario.make_env(episodes)
    obs, _ = env.reset(seed=3, options=scenario.episode_options(3, episodes))
    kalman = KalmanObservationFilter(scenario.control_period) if scenario.observation_filter == "kalman" else None
    record = Recorder()
    fell = loop(policy, env, obs, scenario.max_episode_steps, kalman, record)
    env.close()
    return fell, record.rows


def _new_loop(policy, env, obs, steps, kalman, record):
    return run_policy(policy, env, obs, steps, observation_filter=kalman, on_step=record)


@pytest.mark.parametrize(
    ("name", "policy"),
    [
        ("noise_5deg_kalman", lambda: LQRPolicy()),
        ("impulse_9000N_saturated", lambda: LQGPolicy()),
        ("tilt_25deg", lambda: GainPolicy([-60.0, -12.0, 0.0, -2.0])),
    ],
)
def test_the_harness_loop_is_unchanged(name, policy):
    old_fell, old_rows = _scenario_run(replaced_harness_loop, name, policy())
    new_fell, new_rows = _scenario_run(_new_loop, name, policy())
    assert np.array_equal(new_fell, old_fell) and len(new_rows) == len(old_rows)
    for new, old in zip(new_rows, old_rows):
        assert all(np.array_equal(a, b) for a, b in zip(new, old))


def _robustness_run(policy, new: bool):
    """Nine tilts from -0.5 to 0.5 rad for 3 s (some fall), as ``survives`` runs them."""
    starts = np.column_stack([np.linspace(-0.5, 0.5, 9), np.zeros((9, 3))])
    env = robustness._env(9, 3.0, None)
    obs, _ = env.reset(seed=0, options={"initial_state": starts})
    if not new:
        return replaced_robustness_loop(policy, env, obs, robustness._steps(env))
    record = Recorder()
    fell = run_policy(policy, env, obs, robustness._steps(env), on_step=record)
    return fell, [row[1] for row in record.rows], [row[2] for row in record.rows]


@pytest.mark.parametrize("policy", [LQRPolicy, LQGPolicy, lambda: GainPolicy([-60.0, -12.0, 0.0, -2.0])])
def test_the_robustness_loop_is_unchanged_and_some_runs_fall(policy):
    """float32 policies (every policy of the package): stepping with their actions as float64
    is stepping with them as float32."""
    old_fell, old_states, old_currents = _robustness_run(policy(), new=False)
    new_fell, new_states, new_currents = _robustness_run(policy(), new=True)
    assert np.array_equal(new_fell, old_fell) and 0 < new_fell.sum() < 9
    assert np.array_equal(np.array(new_states), np.array(old_states))
    assert np.array_equal(np.array(new_currents), np.array(old_currents))


def test_an_ended_episode_is_hidden_from_the_policy_and_not_counted_twice():
    seen_rows = []

    class Spy(LQRPolicy):
        def predict(self, observation, state=None, episode_start=None, deterministic=False):
            seen_rows.append((np.array(observation), np.array(episode_start)))
            return super().predict(observation, state, episode_start, deterministic)

    env = robustness._env(2, 2.0, None)
    obs, _ = env.reset(seed=0, options={"initial_state": np.array([[0.0, 0, 0, 0], [0.45, 3.0, 0, 0]])})
    alive_rows = []
    fell = run_policy(
        Spy(), env, obs, robustness._steps(env), on_step=lambda alive, info: alive_rows.append(alive.copy())
    )
    assert fell.tolist() == [False, True]
    ended = next(k for k, alive in enumerate(alive_rows) if not alive[1])
    assert all(np.all(seen[1] == 0.0) for seen, _ in seen_rows[ended:])
    assert seen_rows[0][1].all() and not any(start.any() for _, start in seen_rows[1:])
    assert len(alive_rows) == robustness._steps(env)


@pytest.mark.parametrize(("actions", "match"), [(np.zeros(3), "shape"), (np.array([[0.0], [np.nan]]), "non-finite")])
def test_bad_actions_are_refused(actions, match):
    with pytest.raises(ValueError, match=match):
        checked_actions(actions, 2)
