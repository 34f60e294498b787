"""The Krang environments: one env, and N envs stepped natively in one call."""

from krang_env.envs.balance import KrangBalanceEnv
from krang_env.envs.vector import KrangBalanceVectorEnv

__all__ = ["KrangBalanceEnv", "KrangBalanceVectorEnv"]
