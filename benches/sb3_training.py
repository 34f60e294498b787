#!/usr/bin/env python
"""How much of SB3's training wall time the Krang environment takes.

    python benches/sb3_training.py [--algos ppo sac td3] [--n-envs 16 64 256] [--steps N]

For each algorithm (with its hyperparameters of ``baselines/hyperparams/<algo>.yml``) and
batch size, the same SB3 ``learn()`` runs twice, interleaved, best of ``--repeats``:

* on the native ``KrangVecEnv`` with the file's wrappers (``NormalizeActions``, ``VecMonitor``,
  ``VecNormalize``), as ``baselines/train_sb3.py`` trains;
* on a trivial VecEnv of the same spaces that does no work (zero observations, reward 1, an
  episode end every 5000 steps) under the same wrappers.

The environment's share of the training wall time is ``1 - t_trivial / t_krang``; the
target is at most 5 %. The share is a difference of two noisy timings: on a shared machine
compare it within one run, and read shares under ~2 % as "not measurable".
"""

from __future__ import annotations

import argparse
import importlib.util
import time
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv

from krang_env.integrations.sb3 import KrangVecEnv

ROOT = Path(__file__).resolve().parent.parent
TARGET_SHARE = 0.05


def _train_module():
    spec = importlib.util.spec_from_file_location("train_sb3", ROOT / "baselines" / "train_sb3.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class TrivialVecEnv(VecEnv):
    """The spaces of the Krang task and nothing else: zero observations, reward 1, every env
    done every ``episode`` steps."""

    render_mode = None

    def __init__(self, n_envs: int, episode: int = 5000):
        limit = np.float32(50.0)
        super().__init__(
            n_envs,
            spaces.Box(-np.inf, np.inf, (4,), np.float32),
            spaces.Box(-limit, limit, (1,), np.float32),
        )
        self.episode = episode
        self.t = 0
        self._obs = np.zeros((n_envs, 4), dtype=np.float32)

    def reset(self):
        self.t = 0
        return self._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        pass

    def step_wait(self):
        self.t += 1
        done = self.t % self.episode == 0
        dones = np.full(self.num_envs, done)
        infos = [
            {"TimeLimit.truncated": True, "terminal_observation": self._obs[0].copy()} if done else {}
            for _ in range(self.num_envs)
        ]
        return self._obs.copy(), np.ones(self.num_envs, dtype=np.float32), dones, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self, attr_name)] * self.num_envs

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any) -> list[Any]:
        return [getattr(self, method_name)(*args, **kwargs)] * self.num_envs

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False] * self.num_envs


def _time_learn(train: Any, algo: str, base: VecEnv, params: dict[str, Any], steps: int) -> float:
    args = argparse.Namespace(seed=0, device="cpu", tensorboard_log=None)
    env = train.wrap(base, params)
    model = train.make_model(algo, env, params, args)
    start = time.perf_counter()
    model.learn(steps)
    elapsed = time.perf_counter() - start
    env.close()
    return elapsed


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    p.add_argument("--algos", nargs="+", default=["ppo", "sac", "td3"], choices=["ppo", "sac", "td3"])
    p.add_argument("--n-envs", nargs="+", type=int, default=[16, 64, 256])
    p.add_argument(
        "--steps",
        type=int,
        default=0,
        help="timesteps per run (0: 65536 for PPO, 8192 past learning_starts for SAC/TD3)",
    )
    p.add_argument("--repeats", type=int, default=2, help="best of this many interleaved runs")
    args = p.parse_args()
    import torch

    torch.set_num_threads(1)
    train = _train_module()
    print(
        f"{'algo':<5} {'n_envs':>6} {'steps':>7} {'krang s':>8} {'trivial s':>9} {'steps/s':>8} {'env share':>9}  "
        f"target <= {TARGET_SHARE:.0%}"
    )
    for algo in args.algos:
        params = train.read_hyperparams(train.HYPERPARAMS / f"{algo}.yml", "KrangBalance-v0")
        for n in args.n_envs:
            run = dict(params, n_envs=n)
            if algo == "ppo":
                steps = args.steps or 65536
                run["n_steps"] = max(steps // n // 4, 8)
                run["batch_size"] = min(int(run["batch_size"]), run["n_steps"] * n)
            else:
                steps = args.steps or int(run.get("learning_starts", 0)) + 8192
            best = {"krang": np.inf, "trivial": np.inf}
            for _ in range(args.repeats):
                best["krang"] = min(
                    best["krang"],
                    _time_learn(
                        train, algo, KrangVecEnv(n, "KrangBalance-v0", seed=0, **run["env_kwargs"]), run, steps
                    ),
                )
                best["trivial"] = min(best["trivial"], _time_learn(train, algo, TrivialVecEnv(n), run, steps))
            share = 1.0 - best["trivial"] / best["krang"]
            verdict = "PASS" if share <= TARGET_SHARE else "MISS"
            print(
                f"{algo:<5} {n:>6} {steps:>7} {best['krang']:>8.2f} {best['trivial']:>9.2f} "
                f"{steps / best['krang']:>8.0f} {share:>9.1%}  {verdict}",
                flush=True,
            )


if __name__ == "__main__":
    main()
