#!/usr/bin/env python
"""Train a learned balancer for Krang with RLlib (new API stack), on a local Ray or a cluster.

Example::

    python baselines/train_rllib.py --algo ppo --env KrangBalance-v0 \\
        --num-env-runners 2 --num-envs-per-env-runner 64 --timesteps 600000 --out runs/rllib_ppo_s0

Each of the R env runners steps its N envs as one native ``KrangBalanceVectorEnv`` (RLlib's
``gym_env_vectorize_mode="vector_entry_point"``, :mod:`krang_env.integrations.rllib`), with the training
reward and the hyperparameters of ``baselines/train_sb3.py`` where RLlib has the same knob,
observations normalised by RLlib's ``MeanStdFilter`` and actions by RLlib's own ``[-1, 1]``
scaling. Without ``--address`` a local Ray starts on this machine (``--num-cpus``); with it, the
run joins that cluster (every node needs krang-env installed).

``--out`` receives ``checkpoint/`` (RLlib's, saved every ``--checkpoint-every`` iterations and
at the end), ``krang.json`` and ``actor.npz`` (the deterministic actor, loadable by
:func:`krang_env.learned.load` without Ray or torch), ``progress.json`` (return and throughput
per iteration) and ``eval.json`` (the saved policy and LQR on the same seeded nominal
episodes). Ctrl-C stops the run early and saves the algorithm as it stands (the record counts
the completed iterations).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any, Optional

import krang_env
from krang_env.arguments import ArgumentParser
from krang_env.envs.registration import VARIANTS
from krang_env.integrations.ray_cluster import ClusterUnreachable, ray_session
from krang_env.integrations.rllib import ALGORITHMS, algorithm_config, env_classes, export_checkpoint
from krang_env.learned import ModelError
from krang_env.seeds import TRAINING_REPORT, check_within


def parse_args(argv: Optional[list[str]] = None) -> argparse.Namespace:
    p = ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--algo", default="ppo", help=f"the RLlib algorithm: {', '.join(ALGORITHMS)}")
    p.add_argument("--env", default="KrangBalance-v0", help="the Krang id to train on")
    p.add_argument("--num-env-runners", type=int, default=2, help="remote env runners (0: sample in the driver)")
    p.add_argument("--num-envs-per-env-runner", type=int, default=16, help="envs each runner steps natively")
    p.add_argument("--timesteps", type=int, default=600_000, help="env steps to sample in all")
    p.add_argument("--iterations", type=int, default=None, help="stop after this many iterations instead")
    p.add_argument("--seed", type=int, default=0, help="RLlib's seed")
    p.add_argument(
        "--address",
        default=None,
        help="join the Ray cluster at this address (auto, HOST:6379 or ray://HOST:10001) [default: a local Ray]",
    )
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of a local Ray [default: all]")
    p.add_argument("--out", type=Path, default=None, help="output folder [default: runs/rllib_<algo>_<env>_s<seed>]")
    p.add_argument("--checkpoint-every", type=int, default=10, help="save the checkpoint every N iterations")
    p.add_argument(
        "--eval-episodes", type=int, default=100, help="seeded nominal episodes for eval.json (as the SB3 recipe's)"
    )
    p.add_argument(
        "--eval-seed",
        type=int,
        default=TRAINING_REPORT.start,
        help="evaluation episode i is seeded eval-seed + i (within the training report's seeds)",
    )
    args = p.parse_args(argv)
    # One line naming the valid values, and nothing started yet.
    if args.algo.lower() not in ALGORITHMS:
        sys.exit(f"train_rllib.py: unknown algorithm {args.algo!r}; choose one of {', '.join(ALGORITHMS)}")
    args.algo = args.algo.lower()
    if args.env not in VARIANTS:
        sys.exit(f"train_rllib.py: unknown env {args.env!r}; choose one of {', '.join(VARIANTS)}")
    for name in ("num_env_runners", "timesteps", "eval_episodes", "checkpoint_every"):
        if getattr(args, name) < (0 if name == "num_env_runners" else 1):
            p.error(f"--{name.replace('_', '-')} must be >= {0 if name == 'num_env_runners' else 1}")
    if args.num_envs_per_env_runner < 1:
        p.error("--num-envs-per-env-runner must be >= 1")
    if args.iterations is not None and args.iterations < 1:
        p.error("--iterations must be >= 1")
    try:
        check_within(TRAINING_REPORT, args.eval_seed, args.eval_episodes, "--eval-seed")
    except ValueError as exc:
        p.error(str(exc))
    if args.out is None:
        args.out = Path("runs") / f"rllib_{args.algo}_{args.env}_s{args.seed}"
    return args


def _sampled(result: dict[str, Any]) -> int:
    """Env steps sampled so far, from an RLlib result dict."""
    return int(result.get("env_runners", {}).get("num_env_steps_sampled_lifetime", 0) or 0)


def train(args: argparse.Namespace) -> dict[str, Any]:
    """Build the algorithm, train it, save the checkpoint; the run's record."""
    config = algorithm_config(
        args.algo,
        args.env,
        num_env_runners=args.num_env_runners,
        num_envs_per_env_runner=args.num_envs_per_env_runner,
        seed=args.seed,
    )
    algo = config.build_algo()
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        holds = sorted(set(env_classes(algo)))
        print(f"train_rllib.py: {args.num_env_runners} env runners, each holding {', '.join(holds)}", flush=True)
        progress = []
        start = time.perf_counter()
        iteration = 0
        checkpoint_dir = str((args.out / "checkpoint").resolve())
        while True:
            try:
                result = algo.train()
            except KeyboardInterrupt:  # stop early, keeping what was learned so far
                print("train_rllib.py: interrupted; saving the algorithm as it stands", flush=True)
                break
            iteration += 1
            runners = result.get("env_runners", {})
            point = {
                "iteration": iteration,
                "timesteps": _sampled(result),
                "wall_s": round(time.perf_counter() - start, 1),
                "episode_return_mean": runners.get("episode_return_mean"),
                "episode_len_mean": runners.get("episode_len_mean"),
            }
            progress.append(point)
            print(json.dumps(point), flush=True)
            if iteration % args.checkpoint_every == 0:
                algo.save_to_path(checkpoint_dir)
            if args.iterations is not None and iteration >= args.iterations:
                break
            if args.iterations is None and point["timesteps"] >= args.timesteps:
                break
        if not progress:
            sys.exit("train_rllib.py: interrupted before the first iteration completed; nothing saved")
        wall_s = time.perf_counter() - start
        checkpoint = algo.save_to_path(checkpoint_dir)
    finally:
        algo.stop()
    return {
        "checkpoint": str(checkpoint),
        "progress": progress,
        "wall_s": round(wall_s, 1),
        "timesteps": progress[-1]["timesteps"],
        "env_classes": holds,
    }


def evaluate_saved(out: Path, episodes: int, seed: int) -> dict[str, Any]:
    """The exported policy (loaded as a user would, without Ray) and LQR on the same seeded
    nominal episodes."""
    from krang_env.control.policies import LQRPolicy
    from krang_env.evaluation import evaluate
    from krang_env.learned import load

    result: dict[str, Any] = {}
    for label, policy in (("policy", load(out)), ("LQR", LQRPolicy())):
        r = evaluate(policy, ["nominal"], episodes=episodes, seed=seed).results[0]
        result[label] = {"success_rate": r.success_rate, "cost_mean": r.cost_mean}
    result.update(episodes=episodes, seeds=[seed, seed + episodes - 1], scenario="nominal")
    return result


def main(argv: Optional[list[str]] = None) -> None:
    args = parse_args(argv)
    try:
        with ray_session(args.address, num_cpus=args.num_cpus, feature="training with RLlib"):
            run = train(args)
    except ClusterUnreachable as exc:
        sys.exit(f"train_rllib.py: {exc}")
    except ImportError as exc:
        sys.exit(f"train_rllib.py: {exc}")
    record = {
        "trainer": "baselines/train_rllib.py",
        "seed": args.seed,
        "timesteps": run["timesteps"],
        "wall_s": run["wall_s"],
        "num_env_runners": args.num_env_runners,
        "num_envs_per_env_runner": args.num_envs_per_env_runner,
        "env_classes": run["env_classes"],
        "krang_env": krang_env.__version__,
        "python": platform.python_version(),
    }
    try:
        export_checkpoint(run["checkpoint"], args.out, training=record)
    except ModelError as exc:
        sys.exit(f"train_rllib.py: {exc}")
    (args.out / "progress.json").write_text(json.dumps(run["progress"], indent=1) + "\n", encoding="utf-8")
    evaluation = evaluate_saved(args.out, args.eval_episodes, args.eval_seed)
    (args.out / "eval.json").write_text(json.dumps(evaluation, indent=2) + "\n", encoding="utf-8")
    print(
        f"train_rllib.py: {run['timesteps']} steps in {run['wall_s']:.0f} s; nominal success "
        f"{evaluation['policy']['success_rate']:.0%} (LQR {evaluation['LQR']['success_rate']:.0%}); "
        f"saved to {args.out}"
    )


if __name__ == "__main__":
    main()
