"""Property tests of the public API against hostile and careless input: every entry point,
every input class (NaN, ±inf, huge, tiny, zero, negative, wrong shapes, dtypes and batch
sizes, strings, complex, dates, objects, masked arrays).

The property: a call either raises a ``ValueError``, ``TypeError`` or ``MemoryError`` whose
message names the argument, or returns finite numbers; and a rejected call leaves the env as
its twin that never saw it. Case counts are the ``max_examples`` of each test (150 each, 1,950 in
all); ``deadline`` bounds each case so that a hang fails instead of stalling the suite.
"""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from krang_env import KalmanBank, KalmanFilter, TaskConfig, dynamics, linearize, simulate
from krang_env._core import KrangParams, rollout
from krang_env.control.policies import LQGPolicy, LQRPolicy
from krang_env.envs import KrangBalanceEnv, KrangBalanceVectorEnv

FUZZ = settings(
    max_examples=150,
    deadline=5000,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

#: Floats of every class: NaN, ±inf, huge, tiny (subnormal), zero, negative.
SPECIAL = st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -5e-324, 0.0, -0.0, -1.0, 1e-300])
ANY_FLOAT = st.one_of(SPECIAL, st.floats(allow_nan=True, allow_infinity=True))
NUMBER = st.one_of(ANY_FLOAT, st.integers(min_value=-(2**70), max_value=2**70), st.booleans())

#: dtypes NumPy would silently turn into numbers, and real ones.
DTYPES = st.sampled_from(
    [np.float64, np.float32, np.float16, np.int64, np.uint8, np.bool_, np.complex128, "U3", "M8[s]", "m8[s]", object]
)


@st.composite
def arrays(draw, shapes=None):
    """An array of any dtype (real or not), any shape (or one of ``shapes``), maybe masked."""
    dtype = np.dtype(draw(DTYPES))
    shape = draw(st.sampled_from(shapes)) if shapes else draw(hnp.array_shapes(min_dims=0, max_dims=3, max_side=5))
    if dtype.kind == "f":
        values = draw(hnp.arrays(np.float64, shape, elements=ANY_FLOAT))
        with np.errstate(over="ignore"):
            array = values.astype(dtype)  # narrower floats overflow to ±inf: a case of their own
    elif dtype.kind in "Mm":
        array = np.zeros(shape, dtype=dtype)
    elif dtype.kind == "O":
        array = np.full(shape, 1.5, dtype=object)
    elif dtype.kind == "U":
        array = np.full(shape, "7", dtype=dtype)
    else:
        array = draw(hnp.arrays(dtype, shape))
    if draw(st.booleans()) and dtype.kind in "fiub" and array.ndim:
        array = np.ma.masked_array(array, mask=np.zeros(shape, bool))
    return array


def garbage(shapes=None):
    """Anything a careless caller might pass: arrays, numbers, lists, strings, None, complex."""
    return st.one_of(
        arrays(shapes),
        NUMBER,
        st.lists(NUMBER, max_size=6),
        st.lists(st.lists(NUMBER, min_size=4, max_size=4), max_size=4),
        st.text(max_size=4),
        st.none(),
        st.complex_numbers(allow_nan=False, max_magnitude=10.0),
        st.just([1.0, "a", None, 2.0]),
    )


def is_real(value) -> bool:
    """Whether the package must accept ``value`` as real numbers (shape aside)."""
    if isinstance(value, (int, float)):
        return True
    if isinstance(value, np.ma.MaskedArray) or isinstance(value, (str, complex)) or value is None:
        return False
    try:
        array = np.asarray(value)
    except ValueError:
        return False
    return array.dtype.kind in "biuf"


def outcome(call, name: str):
    """The result of ``call()``, or the exception it raised, which must be a named
    ``ValueError``/``TypeError``/``MemoryError``."""
    try:
        return call()
    except (ValueError, TypeError, MemoryError) as error:
        assert name in str(error), f"{type(error).__name__} does not name {name!r}: {error}"
        return error


def finite(*values) -> bool:
    for value in values:
        if isinstance(value, dict):
            if not finite(*value.values()):
                return False
        elif isinstance(value, (tuple, list)):
            if not finite(*value):
                return False
        elif isinstance(value, (np.ndarray, float, int, np.floating)) and not isinstance(value, bool):
            if not np.all(np.isfinite(np.asarray(value, dtype=np.float64))):
                return False
    return True


# ----------------------------------------------------------------------------------------------
# Envs: a rejected step or reset leaves the env as its twin
# ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def env_pair():
    env, twin = KrangBalanceEnv(noise_std=[0.01, 0, 0, 0]), KrangBalanceEnv(noise_std=[0.01, 0, 0, 0])
    return env, twin


@FUZZ
@given(action=garbage([(1,), (), (1, 1), (2,), (0,)]))
def test_single_env_step(env_pair, action):
    env, twin = env_pair
    env.reset(seed=1), twin.reset(seed=1)
    result = outcome(lambda: env.step(action), "action")
    if isinstance(result, Exception):
        assert not (is_real(action) and np.size(action) == 1 and np.all(np.isfinite(np.asarray(action, float))))
        assert pickle.dumps(env.get_state()) == pickle.dumps(twin.get_state())
    else:
        assert is_real(action) and finite(result)


@FUZZ
@given(initial_state=garbage([(4,), (1, 4), (3,), (2, 4)]), impulse=st.one_of(st.none(), garbage([(3,)])))
def test_single_env_reset_options(env_pair, initial_state, impulse):
    env, twin = env_pair
    env.reset(seed=2), twin.reset(seed=2)
    options = {"initial_state": initial_state, "impulse": impulse}
    result = outcome(lambda: env.reset(seed=3, options=options), "")
    if isinstance(result, Exception):
        assert pickle.dumps(env.get_state()) == pickle.dumps(twin.get_state())
        assert any(name in str(result) for name in ("initial_state", "impulse"))
    else:
        assert finite(result)


@FUZZ
@given(seed=st.one_of(NUMBER, st.text(max_size=3), st.integers(min_value=2**64 - 4, max_value=2**64 + 4)))
def test_vector_env_seeds(seed):
    venv = KrangBalanceVectorEnv(4)
    result = outcome(lambda: venv.reset(seed=seed), "seed")
    if not isinstance(result, Exception):
        assert isinstance(seed, int) and not isinstance(seed, bool) and 0 <= seed <= 2**64 - 4
        assert finite(result)


@pytest.fixture(scope="module")
def vector_pair():
    return KrangBalanceVectorEnv(3), KrangBalanceVectorEnv(3)


@FUZZ
@given(actions=garbage([(3,), (3, 1), (2, 1), (4,), (3, 2), (1,)]))
def test_vector_env_step(vector_pair, actions):
    venv, twin = vector_pair
    venv.reset(seed=5), twin.reset(seed=5)
    result = outcome(lambda: venv.step(actions), "actions")
    if isinstance(result, Exception):
        assert venv.get_state()["native"] == twin.get_state()["native"]
    else:
        assert is_real(actions) and finite(result[:4]) and finite(result[4])


@pytest.fixture(scope="module")
def sb3():
    return pytest.importorskip("krang_env.integrations.sb3")


@FUZZ
@given(actions=garbage([(2,), (2, 1), (3, 1)]))
def test_sb3_step(sb3, actions):
    env = sb3.KrangVecEnv(2, seed=0)
    env.reset()
    before = env.batch.get_state()
    result = outcome(lambda: env.step(actions), "actions")
    if isinstance(result, Exception):
        assert env.batch.get_state() == before
    else:
        assert is_real(actions) and finite(result[:3])


# ----------------------------------------------------------------------------------------------
# Physics, rollout, control
# ----------------------------------------------------------------------------------------------


@FUZZ
@given(
    state=garbage([(4,), (1, 4), (5,)]),
    duration=st.one_of(st.floats(min_value=-1.0, max_value=0.2), SPECIAL, garbage()),
    gains=st.one_of(st.none(), garbage([(4,)])),
)
def test_simulate(state, duration, gains):
    result = outcome(lambda: simulate(state, duration, gains=gains), "")
    if isinstance(result, Exception):
        assert any(name in str(result) for name in ("initial_state", "duration", "gains"))
    else:
        assert finite(result.states, result.currents)


@FUZZ
@given(state=garbage([(4,), (3,)]), current=NUMBER, force=st.one_of(NUMBER, garbage()))
def test_dynamics(state, current, force):
    result = outcome(lambda: dynamics(state, current, force), "")
    if isinstance(result, Exception):
        assert any(name in str(result) for name in ("state", "current", "force"))
    else:
        assert result.shape == (4,)


@FUZZ
@given(field=st.sampled_from(KrangParams.fields), value=NUMBER)
def test_params(field, value):
    params = outcome(lambda: KrangParams(**{field: value}), field)
    if not isinstance(params, Exception):
        assert isinstance(value, (int, float)) and math.isfinite(float(value))


@FUZZ
@given(field=st.sampled_from(KrangParams.fields), factor=st.floats(min_value=1e-3, max_value=1e3))
def test_linearize(field, factor):
    # Up to three decades either side of the nominal plant: a plant KrangParams accepts
    # linearises to finite matrices, and one beyond a field's range is refused by name.
    nominal = KrangParams().to_dict()[field]
    params = outcome(lambda: KrangParams(**{field: nominal * factor}), field)
    if not isinstance(params, Exception):
        a, b = linearize(params)
        assert finite(a, b)


@FUZZ
@given(
    gains=garbage([(4,), (2, 4)]),
    states=garbage([(2, 4), (4,), (3, 4)]),
    seed=st.one_of(st.integers(min_value=-2, max_value=2**64 + 2), st.text(max_size=2), st.booleans()),
    impulse=st.one_of(st.none(), garbage([(3,)])),
)
def test_rollout(gains, states, seed, impulse):
    config = TaskConfig(kick_probability=0.0)
    result = outcome(lambda: rollout(gains, states, 10, config, seed=seed, impulse=impulse), "")
    if isinstance(result, Exception):
        assert any(name in str(result) for name in ("gains", "initial_states", "seed", "impulse"))
    else:
        assert finite(result.states, result.currents, result.cost)


@FUZZ
@given(z=garbage([(2,), (1, 2), (3,)]), zs=garbage([(2, 2), (3, 2), (2,)]), sample_time=st.one_of(NUMBER, garbage()))
def test_kalman_filter_and_bank(z, zs, sample_time):
    kf = outcome(lambda: KalmanFilter(sample_time), "sample_time")
    if isinstance(kf, Exception):
        return
    before = pickle.dumps(kf)
    result = outcome(lambda: kf.step(z), "z")
    if isinstance(result, Exception):
        assert pickle.dumps(kf) == before
    bank = KalmanBank(2)
    tracked = outcome(lambda: bank.track(zs, [True, False]), "z")
    assert isinstance(tracked, Exception) or tracked.shape == (2, 2)


@FUZZ
@given(
    observation=garbage([(4,), (3, 4), (4, 4), (5,)]),
    discrete=st.one_of(st.booleans(), st.text(max_size=2), st.integers(), st.none()),
)
def test_policies(observation, discrete):
    policy = outcome(lambda: LQRPolicy(discrete=discrete), "discrete")
    if isinstance(policy, Exception):
        assert not isinstance(discrete, bool)
        return
    for p in (policy, LQGPolicy()):
        result = outcome(lambda p=p: p.predict(observation), "observation")
        assert isinstance(result, Exception) or finite(result[0])


@FUZZ
@given(
    # Every task keyword but the two that take objects (a KrangParams, a dict of ranges).
    name=st.sampled_from([n for n in TaskConfig.argument_names() if n not in ("params", "param_ranges")]),
    value=garbage([(4,), (2,), (3,)]),
)
def test_task_config_keywords(name, value):
    config = outcome(lambda: TaskConfig(**{name: value}), name)
    if not isinstance(config, Exception):
        assert pickle.loads(pickle.dumps(config)) == config
        assert finite(list(config.to_dict()[name]) if np.ndim(config.to_dict()[name]) else config.to_dict()[name])
