"""The task vocabulary is the core's: one constructor with the envs' keyword names, its
defaults read back from it, its checks done once, with one mapping of errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

import krang_env
import krang_env.evaluation.scenarios
from krang_env import KrangParams, LQGPolicy, LQRPolicy, NumericalError, TaskConfig
from krang_env.envs import KrangBalanceEnv, KrangBalanceVectorEnv
from krang_env.envs.task import TASK_ARGUMENTS


def test_the_constructor_takes_exactly_the_env_task_arguments():
    names = TaskConfig.argument_names()
    assert set(names) == set(TASK_ARGUMENTS) | {"max_episode_steps"}
    assert set(TaskConfig.defaults()) == set(names)
    with pytest.raises(TypeError, match="KrangBalanceEnv.*'kick'.*valid task arguments: action_delay, .*action_repeat"):
        KrangBalanceEnv(kick={"probability": 0.0})


def test_defaults_are_the_core_constants_and_round_trip():
    defaults = TaskConfig.defaults()
    assert defaults["control_period"] == krang_env.DEFAULT_CONTROL_PERIOD == 0.002
    assert defaults["max_current"] == krang_env.DEFAULT_MAX_CURRENT == 50.0
    assert defaults["phi_limit"] == krang_env._core.DEFAULT_PHI_LIMIT
    assert defaults["initial_state_range"] == [krang_env._core.DEFAULT_INITIAL_TILT, 0.0, 0.0, 0.0]
    assert defaults["reward_cost_scale"] == defaults["reward_current_weight"] * 50.0**2
    assert TaskConfig(**defaults) == TaskConfig()
    assert KrangBalanceEnv().task_config == TaskConfig()
    custom = TaskConfig(
        params=KrangParams(body_mass=100.0),
        max_current=None,
        x_limit=2.0,
        max_episode_steps=7,
        action_repeat=3,
        noise_std=(0.1, 0.0, 0.0, 0.2),
        kick_magnitude=(5.0, 6.0),
        param_ranges={"body_mass": (0.8, 1.2)},
        reward_state_weights=(1.0, 2.0, 3.0, 4.0),
    )
    assert TaskConfig(**custom.to_dict()) == custom != TaskConfig()
    assert custom.param_ranges == {"body_mass": (0.8, 1.2)} and custom.kick_magnitude == (5.0, 6.0)


def test_python_side_reads_the_defaults_back():
    policy = LQRPolicy()
    assert policy.control_period == krang_env.DEFAULT_CONTROL_PERIOD
    assert policy.max_current == krang_env.DEFAULT_MAX_CURRENT
    assert LQGPolicy().sample_time == krang_env.DEFAULT_CONTROL_PERIOD
    nominal = krang_env.evaluation.scenarios.get("nominal")
    assert nominal.control_period == krang_env.DEFAULT_CONTROL_PERIOD and nominal.max_current == 50.0


@pytest.mark.parametrize(
    "name, value",
    [
        ("control_period", "0.002"),
        ("max_current", True),
        ("phi_limit", [0.5]),
        ("max_episode_steps", 10.0),
        ("kick_start", "ab"),
        ("kick_magnitude", (1.0, "2")),
        ("kick_probability", None),
        ("param_ranges", [("body_mass", (0.9, 1.1))]),
        ("params", {"body_mass": 100.0}),
        ("noise_std", object()),
    ],
)
def test_wrong_types_are_a_type_error_naming_the_argument(name, value):
    with pytest.raises(TypeError, match=name):
        TaskConfig(**{name: value})
    with pytest.raises(TypeError, match=name):
        KrangBalanceVectorEnv(2, **{name: value})


@pytest.mark.parametrize(
    "name, value, valid",
    [
        ("control_period", -1.0, "> 0"),
        ("max_current", 0.0, "> 0"),
        ("max_episode_steps", 0, ">= 1"),
        ("max_episode_steps", -(2**70), ">= 1"),
        ("kick_probability", 1.5, "[0, 1]"),
        ("kick_start", (5.0, 1.0), "low <= high"),
        ("param_ranges", {"mass": (0.9, 1.1)}, "body_mass"),
        ("reward_cost_scale", -1.0, "> 0"),
        ("noise_std", (0.1, 0.0), "shape (4,)"),
    ],
)
def test_bad_values_are_a_value_error_naming_the_argument_and_range(name, value, valid):
    with pytest.raises(ValueError) as excinfo:
        TaskConfig(**{name: value})
    assert name in str(excinfo.value) and valid in str(excinfo.value)
    assert not isinstance(excinfo.value, NumericalError)


def test_the_same_mistake_raises_the_same_error_everywhere():
    sb3 = pytest.importorskip("krang_env.integrations.sb3")
    makers = [
        lambda **kw: KrangBalanceEnv(**kw),
        lambda **kw: KrangBalanceVectorEnv(2, **kw),
        lambda **kw: sb3.KrangVecEnv(2, **kw),
        lambda **kw: LQRPolicy(**kw),
        lambda **kw: krang_env.rollout(np.zeros(4), np.zeros(4), 10, **kw),
    ]
    for make in makers:
        with pytest.raises(ValueError, match="control_period"):
            make(control_period=-1.0)
        with pytest.raises(TypeError, match="control_period"):
            make(control_period="fast")
        with pytest.raises(TypeError, match="max_current"):
            make(max_current=True)


def test_numerical_failure_is_its_own_value_error():
    assert issubclass(NumericalError, ValueError) and NumericalError is krang_env._core.NumericalError
    # (A, B) = (1, 0) is not stabilisable: no Riccati solution exists.
    with pytest.raises(NumericalError, match="stabilis"):
        krang_env.lqr(np.eye(1), np.zeros((1, 1)), np.eye(1), np.eye(1))
    with pytest.raises(ValueError) as excinfo:
        krang_env.lqr(np.eye(2), np.zeros((1, 1)), np.eye(2), np.eye(1))
    assert not isinstance(excinfo.value, NumericalError), "a shape mismatch is a bad argument"


def test_sb3_checks_actions_in_the_core():
    sb3 = pytest.importorskip("krang_env.integrations.sb3")
    env = sb3.KrangVecEnv(2)
    env.reset()
    for bad, match in [(np.array([0.0, math.nan]), "finite"), (np.zeros(3), "shape")]:
        with pytest.raises(ValueError, match=match):
            env.step_async(bad)
    with pytest.raises(TypeError, match="actions must hold real numbers"):
        env.step_async(["a", "b"])
    np.testing.assert_array_equal(env.batch.check_actions(np.array([[1.0], [2.0]], np.float32)), [1.0, 2.0])


@pytest.mark.parametrize(
    "options, error, name",
    [
        ({"initial_state": [np.nan, 0.0, 0.0, 0.0]}, ValueError, "initial_state"),
        ({"initial_state": np.zeros((3, 4))}, ValueError, "initial_state"),
        ({"initial_state": "upright"}, TypeError, "initial_state"),
        ({"impulse": "abc"}, TypeError, "impulse"),
        ({"impulse": (100.0, 1.0, -0.1)}, ValueError, "impulse"),
        ({"params": {"body_mass": 100.0}}, TypeError, "params"),
    ],
)
def test_reset_options_are_checked_by_the_core_before_anything_changes(options, error, name):
    env = KrangBalanceVectorEnv(2)
    env.reset(seed=0)
    state = env.batch.state(1).copy()
    with pytest.raises(error, match=name):
        env.reset(seed=1, options=options)
    with pytest.raises(error, match=name):
        krang_env._core.Batch.check_reset(2, **options, fix_impulse="impulse" in options)
    assert env.batch.state(1).tobytes() == state.tobytes()
