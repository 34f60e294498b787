"""krang-env: Krang, a two-wheeled balancing robot, as a wheeled inverted pendulum.

The physics runs in Rust (``krang_env._core``); this package re-exports it and adds the
Gymnasium environments, the LQR reference policies and the evaluation tools.
"""

from krang_env._core import (
    DEFAULT_CONTROL_PERIOD,
    DEFAULT_MAX_CURRENT,
    KalmanFilter,
    KrangParams,
    Simulation,
    discretize,
    dlqr,
    dynamics,
    energy,
    linearize,
    lqr,
    simulate,
)

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_CONTROL_PERIOD",
    "DEFAULT_MAX_CURRENT",
    "KalmanFilter",
    "KrangParams",
    "Simulation",
    "discretize",
    "dlqr",
    "dynamics",
    "energy",
    "linearize",
    "lqr",
    "simulate",
]
