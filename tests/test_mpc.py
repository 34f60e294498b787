"""The constrained-MPC reference: exactly dlqr where no constraint is active, never beyond the
limit, the blocked QP against an independent solve (scipy's L-BFGS-B on a model built here
from scipy's discretisation and Riccati solver), arguments checked, batches row for row
whatever the thread count, and the policy's SB3 contract."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
import scipy.signal

import krang_env
from krang_env import DEFAULT_CONTROL_PERIOD, MPC, KrangParams, LQRPolicy, MPCPolicy

U_MAX = 50.0


@pytest.fixture(scope="module")
def mpc():
    return MPC()


def random_states(n, scale, seed):
    return np.random.default_rng(seed).uniform(-1, 1, (n, 4)) * np.asarray(scale)


def test_equals_dlqr_wherever_no_constraint_is_active(mpc):
    states = random_states(3000, [0.05, 0.2, 0.5, 0.5], 0)
    free = np.array([mpc.unconstrained(s) for s in states])
    assert free.sum() > 1500
    u = mpc.control(states)
    # LQRPolicy's float64 feedback: dlqr's gain on the same discretised model.
    want = 0.0 - states[free] @ LQRPolicy().gains
    np.testing.assert_allclose(u[free], want, rtol=1e-13, atol=1e-13)
    np.testing.assert_array_equal(mpc.K, LQRPolicy().K)


def test_never_beyond_the_limit(mpc):
    states = random_states(300, [1.0, 5.0, 20.0, 20.0], 1)
    u = mpc.control(states)
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= U_MAX + 1e-9)
    assert np.mean(np.abs(u) > U_MAX - 1e-3) > 0.3


def condensed_problem(blocks, horizon):
    """``(H, F, W, Phi)``: the blocked cost ``v^T H v + 2 (F x0)^T v`` built here, and the maps
    of the predicted unstable mode at each block end from ``v`` and ``x0``."""
    A, B = krang_env.linearize()
    Ad, Bd, *_ = scipy.signal.cont2discrete((A, B, np.eye(4), np.zeros((4, 1))), DEFAULT_CONTROL_PERIOD)
    Q, R = np.eye(4), 1.0
    P = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R)
    eigenvalues, left = scipy.linalg.eig(A, left=True, right=False)
    w = left[:, int(np.argmax(eigenvalues.real))].real
    nb = len(blocks)
    H, F = np.diag(R * np.asarray(blocks, float)), np.zeros((nb, 4))
    G, Phi = np.zeros((4, nb)), np.eye(4)
    mode_g, mode_phi = [], []
    k = 0
    for j, length in enumerate(blocks):
        for _ in range(length):
            G = Ad @ G
            G[:, j] += Bd[:, 0]
            Phi = Ad @ Phi
            k += 1
            W = P if k == horizon else Q
            H += G.T @ W @ G
            F += G.T @ W @ Phi
        mode_g.append(w @ G)
        mode_phi.append(w @ Phi)
    return H, F, np.array(mode_g), np.array(mode_phi), w


def test_blocked_qp_matches_an_independent_solve(mpc):
    H, F, mode_g, mode_phi, w = condensed_problem(mpc.block_lengths, mpc.horizon)
    A, B = krang_env.linearize()
    lam = np.max(np.linalg.eigvals(A).real)
    z_max = 0.7 * abs(w @ B[:, 0]) * U_MAX / lam
    checked = 0
    for x0 in random_states(150, [0.2, 0.8, 1.0, 2.0], 2):
        if mpc.unconstrained(x0):
            continue
        f = F @ x0

        def cost(u, f=f):
            return u @ H @ u + 2 * f @ u

        result = scipy.optimize.minimize(
            cost,
            np.zeros(len(H)),
            jac=lambda u, f=f: 2 * H @ u + 2 * f,
            method="L-BFGS-B",
            bounds=[(-U_MAX, U_MAX)] * len(H),
            options={"ftol": 1e-15, "gtol": 1e-10, "maxiter": 10_000},
        )
        v = result.x
        # Only where the reference's plan keeps the mode within its soft limit is it the
        # same problem (the core's slack is then zero).
        if np.max(np.abs(mode_g @ v + mode_phi @ x0)) > 0.95 * z_max:
            continue
        assert np.any(np.abs(v) > U_MAX - 1e-6), "a constraint is active"
        # An interior-point solution is accurate in cost first: the two costs agree to 1e-7,
        # the inputs to 0.2 % of the limit (the interior point stops ~1e-3 A inside a bound).
        got = mpc.solve(x0)
        assert abs(cost(got) - cost(v)) <= 1e-7 * abs(cost(v))
        np.testing.assert_allclose(got, v, atol=2e-3 * U_MAX)
        checked += 1
    assert checked >= 10


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"horizon": 0}, "horizon"),
        ({"horizon": 2001}, "horizon"),
        ({"control_period": 0.0}, "control_period"),
        ({"max_current": -1.0}, "max_current"),
        ({"Q": np.eye(3)}, "Q"),
        ({"Q": -np.eye(4)}, "Q"),
        ({"R": 0.0}, "R"),
        ({"num_threads": 0}, "num_threads"),
    ],
)
def test_bad_arguments_raise_value_error(kwargs, name):
    with pytest.raises(ValueError, match=name):
        MPC(**kwargs)


def test_bad_states_raise_value_error(mpc):
    for states in (np.full(4, np.nan), np.zeros((2, 3)), np.array([0.0, 0.0, 1e7, 0.0])):
        with pytest.raises(ValueError, match="state"):
            mpc.control(states)
    with pytest.raises(TypeError, match="horizon"):
        MPC(horizon=1.5)


def test_batch_equals_single_rows_whatever_the_thread_count():
    states = random_states(40, [0.4, 2.0, 2.0, 5.0], 3)
    one = MPC(horizon=200)
    rows = np.array([one.control(s)[0] for s in states])
    for threads in (1, 2, 4):
        np.testing.assert_array_equal(MPC(horizon=200, num_threads=threads).control(states), rows)


def test_policy_contract():
    policy = MPCPolicy()
    action, state = policy.predict(np.array([0.01, 0.0, 0.0, 0.0]))
    assert action.shape == (1,) and action.dtype == np.float32 and state is None
    batch = random_states(8, [0.3, 1.0, 1.0, 1.0], 4)
    actions, _ = policy.predict(batch, episode_start=np.ones(8, bool))
    assert actions.shape == (8, 1) and actions.dtype == np.float32
    assert np.all(np.abs(actions) <= U_MAX)
    again = pickle.loads(pickle.dumps(policy))
    np.testing.assert_array_equal(again.predict(batch)[0], actions)


def test_policy_overrides_mirror_lqr_policy():
    small = random_states(50, [0.02, 0.05, 0.2, 0.2], 5)
    for overrides in ({}, {"position_control": False}, {"model_params": KrangParams(body_mass=100.0)}):
        mpc = MPCPolicy().with_overrides(**overrides)
        lqr = LQRPolicy().with_overrides(**overrides)
        np.testing.assert_allclose(mpc.predict(small)[0], lqr.predict(small)[0], rtol=1e-6)
    # Without position control the controller does not see x at all.
    blind = MPCPolicy(position_control=False)
    shifted = small.copy()
    shifted[:, 2] += 3.0
    np.testing.assert_array_equal(blind.predict(small)[0], blind.predict(shifted)[0])
    # Without a limit there is nothing to constrain: unclipped LQR.
    large = random_states(20, [0.5, 2.0, 2.0, 5.0], 6)
    free = MPCPolicy(max_current=None)
    assert free.mpc is None
    np.testing.assert_array_equal(free.predict(large)[0], LQRPolicy(max_current=None).predict(large)[0])
    with pytest.raises(TypeError, match="unknown"):
        MPCPolicy().with_overrides(gains=[1, 2, 3, 4])
