"""The training reward's smoothness term: what it charges, when, and that it charges nothing else."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from krang_env.control.policies import LQRPolicy

pytest.importorskip("stable_baselines3")

from krang_env.integrations.sb3 import KrangVecEnv  # noqa: E402
from krang_env.integrations.sb3.smoothness import SmoothCurrent  # noqa: E402

#: The checkout's zoo hyperparameter files (data the trainer reads).
HYPERPARAMS = Path(__file__).resolve().parent.parent / "baselines" / "hyperparams"

# Kicks of 3 kN early and a low fall threshold, so that episodes end and autoreset.
TASK = {"phi_limit": 0.055, "kick_start": (0.0, 0.2), "kick_magnitude": (3000.0, 3000.0)}


@pytest.mark.parametrize("norm", ["squared", "absolute"])
def test_the_charge_is_the_normed_change_of_the_applied_current_within_an_episode(norm):
    n, steps, weight, limit = 4, 400, 0.3, 50.0
    rng = np.random.default_rng(0)
    lqr = LQRPolicy()
    smooth = SmoothCurrent(KrangVecEnv(n, "KrangBalance-v0", seed=5, **TASK), weight, limit, norm)
    plain = KrangVecEnv(n, "KrangBalance-v0", seed=5, **TASK)
    obs_s, obs_p = smooth.reset(), plain.reset()
    previous = np.full(n, np.nan)
    charged = ended = 0
    for _ in range(steps):
        # LQR plus noise, and currents beyond the limit, so the env's clipping is exercised.
        action = np.asarray(lqr.predict(obs_p)[0], np.float64) + rng.normal(scale=30.0, size=(n, 1))
        obs_s, r_s, d_s, info_s = smooth.step(action)
        obs_p, r_p, d_p, info_p = plain.step(action)
        np.testing.assert_array_equal(obs_s, obs_p)
        np.testing.assert_array_equal(d_s, d_p)
        current = np.array([i["current"] for i in info_p])
        assert np.all(np.abs(current) <= limit)
        scaled = (current - previous) / limit
        expected = np.where(np.isnan(previous), 0.0, weight * (scaled**2 if norm == "squared" else np.abs(scaled)))
        np.testing.assert_allclose(r_p - r_s, expected, rtol=1e-5, atol=1e-6)
        charged += int(np.count_nonzero(expected > 1e-4))
        ended += int(d_p.sum())
        previous = np.where(d_p, np.nan, current)
    assert ended > 0, "no episode ended: the first-step rule after an autoreset went untested"
    assert charged > steps, "the noise should have been charged on most steps"


def test_no_weight_charges_nothing_and_reset_forgets_the_last_current():
    a = SmoothCurrent(KrangVecEnv(2, "KrangBalance-v0", seed=1), 0.0, 50.0)
    b = KrangVecEnv(2, "KrangBalance-v0", seed=1)
    a.reset(), b.reset()
    for u in (40.0, -40.0, 10.0):
        action = np.full((2, 1), u)
        np.testing.assert_array_equal(a.step(action)[1], b.step(action)[1])
    heavy = SmoothCurrent(KrangVecEnv(2, "KrangBalance-v0", seed=1), 10.0, 50.0)
    plain = KrangVecEnv(2, "KrangBalance-v0", seed=1)
    heavy.reset(), plain.reset()
    heavy.step(np.full((2, 1), 40.0)), plain.step(np.full((2, 1), 40.0))
    heavy.reset(), plain.reset()
    # The first step after reset is free, however far the current jumps.
    np.testing.assert_array_equal(heavy.step(np.full((2, 1), -40.0))[1], plain.step(np.full((2, 1), -40.0))[1])


@pytest.mark.parametrize(
    ("weight", "limit", "error", "match"),
    [
        (-0.1, 50.0, ValueError, "weight"),
        (float("nan"), 50.0, ValueError, "weight"),
        (0.1, 0.0, ValueError, "current_limit"),
        (0.1, float("inf"), ValueError, "current_limit"),
        ("0.1", 50.0, TypeError, "weight"),
        (True, 50.0, TypeError, "weight"),
    ],
)
def test_bad_settings_are_refused_by_name(weight, limit, error, match):
    with pytest.raises(error, match=match):
        SmoothCurrent(KrangVecEnv(1, "KrangBalance-v0", seed=0), weight, limit)


def test_an_unknown_norm_is_refused_with_the_choices():
    with pytest.raises(ValueError, match="norm must be one of squared, absolute, got 'l3'"):
        SmoothCurrent(KrangVecEnv(1, "KrangBalance-v0", seed=0), 0.1, 50.0, "l3")


def test_the_training_script_refuses_a_bad_weight(capsys):
    pytest.importorskip("yaml")
    from krang_env.training.sb3 import parse_args

    with pytest.raises(SystemExit) as exit_info:
        parse_args(["--smoothness", "-1"], HYPERPARAMS)
    assert exit_info.value.code == 2
    assert "--smoothness" in capsys.readouterr().err
