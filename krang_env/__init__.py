"""krang-env: Krang, a two-wheeled balancing robot, as a wheeled inverted pendulum.

The physics runs in Rust (``krang_env._core``); this package re-exports it and adds the
Gymnasium environments, the LQR reference policies and the evaluation tools.
"""

from krang_env._core import (
    DEFAULT_CONTROL_PERIOD,
    DEFAULT_MAX_CURRENT,
    MPC,
    VERSION,
    KalmanBank,
    KalmanFilter,
    KrangParams,
    NumericalError,
    Simulation,
    TaskConfig,
    discretize,
    dlqr,
    dynamics,
    energy,
    kick_bound,
    linearize,
    lqr,
    simulate,
    tilt_bound,
)
from krang_env.control.policies import LQGPolicy, LQRPolicy, MPCPolicy
from krang_env.control.rollouts import rollout
from krang_env.envs import KrangBalanceEnv, KrangBalanceVectorEnv
from krang_env.envs.registration import register_envs
from krang_env.evaluation import evaluate

__version__ = VERSION

register_envs()

__all__ = [
    "DEFAULT_CONTROL_PERIOD",
    "DEFAULT_MAX_CURRENT",
    "KalmanBank",
    "KalmanFilter",
    "KrangBalanceEnv",
    "KrangBalanceVectorEnv",
    "KrangParams",
    "LQGPolicy",
    "LQRPolicy",
    "MPC",
    "MPCPolicy",
    "NumericalError",
    "Simulation",
    "TaskConfig",
    "discretize",
    "dlqr",
    "dynamics",
    "energy",
    "evaluate",
    "kick_bound",
    "linearize",
    "lqr",
    "register_envs",
    "rollout",
    "simulate",
    "tilt_bound",
]
