"""RLlib's sampling throughput on Krang: env runners on the native vector env against the same
runners on Gymnasium's ``SyncVectorEnv`` of single envs.

Run it from a source checkout in a virtualenv with ``krang-env[rllib]``::

    python benches/rllib_sampling.py            # R = 1, 2 runners x N = 1, 64, 1024 envs
    python benches/rllib_sampling.py --quick    # a smoke run of a few seconds a row

Each row starts R RLlib ``SingleAgentEnvRunner`` actors (one CPU each) from the PPO config of
:func:`krang_env.rllib.algorithm_config` with ``num_envs_per_env_runner = N`` and the given
``gym_env_vectorize_mode``, lets each sample once to warm up, then times one parallel
``sample(num_timesteps=T)`` on all of them, exploring as in training: the RLlib module's
forward pass, its connectors and its episode bookkeeping included, the learner excluded.
env-steps/s is the steps sampled by all runners over that wall time. The box this runs on is
shared and noisy; the ratios matter more than the absolute numbers.
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import sys
import time

import gymnasium
import numpy as np

from krang_env.rllib import NATIVE, SYNC, algorithm_config

MODES = {NATIVE: "KrangBalanceVectorEnv (native)", SYNC: "SyncVectorEnv of KrangBalance-v0"}


def _steps(n: int, quick: bool) -> int:
    """Env steps each runner samples in the timed call: at least 16 vector steps."""
    return max(16 * n, 512 if quick else 4096)


def measure(ray, mode: str, runners: int, n: int, quick: bool) -> float:
    """env-steps/s of ``runners`` env runners with ``n`` envs each in ``mode``."""
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner

    config = algorithm_config(
        "ppo", "KrangBalance-v0", num_env_runners=runners, num_envs_per_env_runner=n, seed=0, vectorize_mode=mode
    )
    remote = ray.remote(num_cpus=1)(SingleAgentEnvRunner)
    actors = [remote.remote(config=config, worker_index=i + 1, num_workers=runners) for i in range(runners)]
    try:
        steps = _steps(n, quick)
        ray.get([a.sample.remote(num_timesteps=steps, random_actions=False) for a in actors])  # warm-up
        start = time.perf_counter()
        batches = ray.get([a.sample.remote(num_timesteps=steps, random_actions=False) for a in actors])
        wall = time.perf_counter() - start
        sampled = sum(sum(len(e) for e in episodes) for episodes in batches)
    finally:
        for a in actors:
            ray.kill(a)
    return sampled / wall


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="N = 1, 64 and short samples (a smoke run)")
    p.add_argument("--runners", type=int, nargs="+", default=[1, 2], help="env runner counts")
    p.add_argument("--envs", type=int, nargs="+", default=None, help="envs per runner [1 64 1024]")
    args = p.parse_args(argv)
    envs = args.envs or ([1, 64] if args.quick else [1, 64, 1024])
    import ray

    print("command: python benches/rllib_sampling.py " + shlex.join(sys.argv[1:] if argv is None else argv))
    print(
        f"python {platform.python_version()}, ray {ray.__version__}, gymnasium {gymnasium.__version__}, "
        f"numpy {np.__version__}, os.cpu_count() = {os.cpu_count()}"
    )
    ray.init(num_cpus=max(args.runners), include_dashboard=False, logging_level="ERROR", log_to_driver=False)
    try:
        rows = []
        for runners in args.runners:
            for n in envs:
                rates = {mode: measure(ray, mode, runners, n, args.quick) for mode in MODES}
                rows.append((runners, n, rates[NATIVE], rates[SYNC]))
                print(f"  measured R = {runners}, N = {n}", file=sys.stderr, flush=True)
    finally:
        ray.shutdown()
    print()
    print(f"| env runners R | envs per runner N | {MODES[NATIVE]} env-steps/s | {MODES[SYNC]} env-steps/s | ratio |")
    print("|---|---|---|---|---|")
    for runners, n, native, sync in rows:
        print(f"| {runners} | {n} | {native:,.0f} | {sync:,.0f} | {native / sync:.2f} |")


if __name__ == "__main__":
    main()
