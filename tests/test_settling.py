"""The one settling-time definition (krang_env.control.settling), and the demo that prints it."""

import math

import numpy as np
import pytest

import krang_env
from krang_env.control.settling import settling_time


def test_settling_time_of_an_exponential():
    t = np.linspace(0.0, 20.0, 20001)
    tau = 1.5
    s = np.zeros((len(t), 4))
    s[:, 0] = np.exp(-t / tau)
    assert settling_time(t, s) == pytest.approx(tau * math.log(50.0), abs=2e-3)
    s[:, 3] = np.exp(-t / (2 * tau))  # the slowest component decides
    assert settling_time(t, s) == pytest.approx(2 * tau * math.log(50.0), abs=2e-3)
    s[:, 2] = 1.0  # x is not asked to settle
    assert settling_time(t, s) == pytest.approx(2 * tau * math.log(50.0), abs=2e-3)
    s[-1, 0] = 1.0  # not settled within the horizon
    assert settling_time(t, s) == math.inf


def test_a_trajectory_at_rest_settles_at_once_and_a_diverging_one_never():
    t = np.linspace(0.0, 1.0, 11)
    assert settling_time(t, np.zeros((11, 4))) == 0.0
    s = np.zeros((11, 4))
    s[5, 1] = np.nan
    assert math.isnan(settling_time(t, s))


@pytest.mark.parametrize(
    ("t", "states", "frac", "name"),
    [
        (np.zeros((2, 2)), np.zeros((2, 4)), 0.02, "t must"),
        (np.zeros(0), np.zeros((0, 4)), 0.02, "t must"),
        (np.zeros(3), np.zeros((2, 4)), 0.02, "states must"),
        (np.zeros(3), np.zeros(3), 0.02, "states must"),
        (np.zeros(3), np.zeros((3, 4)), 1.5, "frac must"),
    ],
)
def test_bad_input_names_the_argument(t, states, frac, name):
    with pytest.raises(ValueError, match=name):
        settling_time(t, states, frac=frac)


def test_the_demo_prints_the_reports_settling_of_the_2000N_kick(capsys):
    from krang_env.demo import main

    assert main([]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines() if line.strip().startswith("2000")]
    assert len(rows) == 2
    # The report (docs/report/report.md, section 4.2) gives 13.40-13.47 s for every force.
    assert all(13.40 <= float(row[-2]) <= 13.47 for row in rows)
    A, B = krang_env.linearize()
    K = krang_env.lqr(A, B, np.eye(4), 1.0)[0][0].copy()
    K[2] = 0.0
    sim = krang_env.simulate([0, 0, 0, 0], 20.0, gains=K, impulse=(2000.0, 0.0, 0.1))
    assert float(rows[0][-2]) == round(settling_time(sim.t, sim.states), 2)
