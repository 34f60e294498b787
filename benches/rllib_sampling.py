"""RLlib's sampling throughput on Krang: env runners on the native vector env against the same
runners on Gymnasium's ``SyncVectorEnv`` of single envs.

Run it from a source checkout in a virtualenv with ``krang-env[rllib]``::

    python benches/rllib_sampling.py            # R = 1, 2 runners x N = 1, 64, 1024 envs
    python benches/rllib_sampling.py --quick    # a smoke run of a few seconds a row

Each row builds R RLlib ``SingleAgentEnvRunner``s, each in its own Ray actor of one CPU, from the PPO config of
:func:`krang_env.integrations.rllib.algorithm_config` with ``num_envs_per_env_runner = N`` and the given
``gym_env_vectorize_mode``, lets each sample a few vector steps to warm up, then times one
parallel ``sample(num_timesteps=T)`` on all of them (T = max(16 N, 1024)), exploring as in training: the RLlib module's
forward pass, its connectors and its episode bookkeeping included, the learner excluded.
env-steps/s is the steps sampled by all runners over that wall time; the two modes of a row
alternate for ``--repeats`` rounds and each keeps its best. The box this runs on is shared and
noisy; the ratios matter more than the absolute numbers.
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

from krang_env.integrations.rllib import NATIVE, SYNC, algorithm_config

MODES = {NATIVE: "KrangBalanceVectorEnv (native)", SYNC: "SyncVectorEnv of KrangBalance-v0"}


def _steps(n: int, quick: bool) -> int:
    """Env steps each runner samples in the timed call: at least 16 vector steps."""
    return max(16 * n, 256 if quick else 1024)


class Sampler:
    """One env runner process, kept for every row: building a ``SingleAgentEnvRunner`` in it
    is cheap once RLlib and torch are imported, which takes most of a minute on a busy box."""

    def build(self, config, worker_index: int, num_workers: int) -> None:
        from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner

        self.runner = SingleAgentEnvRunner(config=config, worker_index=worker_index, num_workers=num_workers)

    def sample(self, steps: int) -> int:
        """Env steps sampled by ``sample(num_timesteps=steps)``, exploring as in training."""
        return sum(len(episode) for episode in self.runner.sample(num_timesteps=steps, random_actions=False))


def measure(ray, samplers: list, mode: str, runners: int, n: int, quick: bool) -> float:
    """env-steps/s of the first ``runners`` samplers as env runners with ``n`` envs each in
    ``mode``."""
    config = algorithm_config(
        "ppo", "KrangBalance-v0", num_env_runners=runners, num_envs_per_env_runner=n, seed=0, vectorize_mode=mode
    )
    active = samplers[:runners]
    ray.get([s.build.remote(config, i + 1, runners) for i, s in enumerate(active)])
    ray.get([s.sample.remote(max(2 * n, 64)) for s in active])  # warm-up
    steps = _steps(n, quick)
    start = time.perf_counter()
    sampled = sum(ray.get([s.sample.remote(steps) for s in active]))
    return sampled / (time.perf_counter() - start)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="N = 1, 64 and short samples (a smoke run)")
    p.add_argument("--runners", type=int, nargs="+", default=[1, 2], help="env runner counts")
    p.add_argument("--envs", type=int, nargs="+", default=None, help="envs per runner [1 64 1024]")
    p.add_argument("--repeats", type=int, default=2, help="measurements of each row and mode (the best is kept)")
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
        samplers = [ray.remote(num_cpus=1)(Sampler).remote() for _ in range(max(args.runners))]
        rows = []
        for runners in args.runners:
            for n in envs:
                # The modes alternate, each keeping its best of the repeats: the box is shared,
                # and a burst of other work should not land on one mode only.
                rates = dict.fromkeys(MODES, 0.0)
                for _ in range(args.repeats):
                    for mode in MODES:
                        rates[mode] = max(rates[mode], measure(ray, samplers, mode, runners, n, args.quick))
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
