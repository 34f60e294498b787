"""KrangBalance as a Stable-Baselines3 ``VecEnv``: N envs held and stepped in one native batch.

SB3 does not take Gymnasium vector envs, and wrapping N single envs in a ``DummyVecEnv`` steps
them one Python call at a time. :class:`KrangVecEnv` instead steps all N envs in one Rust call
while following ``DummyVecEnv``'s semantics exactly (same-step autoreset, ``terminal_observation``,
``TimeLimit.truncated``, ``reset_infos``, seeding), so that it is a drop-in replacement::

    from krang_env.integrations.sb3 import KrangVecEnv
    from stable_baselines3 import PPO

    env = KrangVecEnv(16, "KrangBalance-v0", seed=0)
    model = PPO("MlpPolicy", env).learn(100_000)

This package imports Stable-Baselines3 (and so torch); ``import krang_env`` never imports it.
Install it with ``pip install "krang-env[sb3]"``. Its modules: :mod:`~krang_env.integrations.sb3.vec_env`
(:class:`KrangVecEnv`) and :mod:`~krang_env.integrations.sb3.models` (loading saved models as policies:
:func:`load_sb3_policy`, :class:`NormalizedPolicy`).
"""

from krang_env.integrations.sb3.models import NormalizedPolicy, load_sb3_policy
from krang_env.integrations.sb3.vec_env import KrangVecEnv

__all__ = ["KrangVecEnv", "NormalizedPolicy", "load_sb3_policy"]
