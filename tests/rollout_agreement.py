"""What the tests of every task option share: linear feedback summed as the core sums it, and
the check that the native ``rollout`` and the batch, stepped with the same feedback, agree."""

from __future__ import annotations

import numpy as np


def feedback(gains, state):
    """-K·s summed left to right, as the Rust core sums it, so commands agree to the bit."""
    return -(((gains[0] * state[0] + gains[1] * state[1]) + gains[2] * state[2]) + gains[3] * state[3])


def assert_batch_follows_rollout(batch, result, gains, s0, steps, seed):
    """The batch, seeded env by env from ``seed`` and reset to ``s0``, stepped ``steps`` periods
    with the feedback on the rollout's measurements (0 once an env fell), passes through the
    rollout's states and measurements bit for bit and falls where it fell."""
    n = len(s0)
    batch.seed([(i, seed + i) for i in range(n)])
    obs, info = batch.reset(initial_state=s0)
    fell = np.zeros(n, dtype=bool)
    for k in range(steps):
        up = ~fell
        assert np.array_equal(result.states[up, k], info[0][up]), k
        assert np.array_equal(result.measured[up, k].astype(np.float32), obs[up]), k
        commands = np.array([0.0 if fell[i] else feedback(gains, result.measured[i, k]) for i in range(n)])
        obs, _, terminated, _, info, _ = batch.step(commands)
        fell |= terminated
    assert np.array_equal(result.fell, fell)
