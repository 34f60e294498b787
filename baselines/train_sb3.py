#!/usr/bin/env python
"""Train a learned balancer for Krang with Stable-Baselines3 and compare it with LQR.

Example::

    python baselines/train_sb3.py --algo ppo --env-id KrangBalance-v0 --timesteps 100000 \\
        --n-envs 16 --seed 0 --out runs/ppo_100k

The envs are one native :class:`krang_env.sb3.KrangVecEnv` (all N envs stepped by one Rust
call), wrapped as::

    KrangVecEnv -> NormalizeActions -> VecMonitor -> VecNormalize

``NormalizeActions`` lets the policy act in [-1, 1] (SB3 recommends normalised actions) and
scales to the ±50 A current Box. ``VecNormalize`` normalises the observations (and, for PPO,
the rewards).

The policy acts every ``--action-repeat`` control periods (default 10, i.e. every 20 ms, 50 Hz)
and holds its current in between; training uses the task with a ``control_period`` that many
times longer (the native env holds the current over the period, so this is exact). At the
task's own 2 ms decisions (``--action-repeat 1``) a survival signal spread over ~500 decisions
per fall is too weak for PPO to learn from in a few hundred thousand steps; at 20 ms PPO
learns to balance within ~100k-300k steps. ``--timesteps`` counts policy decisions (SB3
timesteps).

``--out`` receives ``model.zip``, ``vecnormalize.pkl`` (the observation statistics; load with
``VecNormalize.load(path, NormalizeActions(KrangVecEnv(...)))``) and ``eval.txt`` (the
summary and table printed at the end).

At the end, the trained policy (deterministic, on the task itself at 2 ms, holding each action
for ``--action-repeat`` periods) and the report's LQR gains (``Q = I``, ``R = 1``:
``u = -K obs`` every 2 ms, clipped to ±50 A) run the same ``--eval-episodes`` episodes (same
seeds, so the same starts and kicks), and a table of mean episode return and fall rate is
printed.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any, Optional

import numpy as np

try:
    import stable_baselines3 as sb3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor, VecNormalize
except ImportError:  # pragma: no cover
    sys.exit('train_sb3.py needs Stable-Baselines3: pip install "krang-env[sb3]"')

import gymnasium
from gymnasium import spaces

import krang_env
from krang_env.sb3 import KrangVecEnv

#: Default number of envs per algorithm: on-policy PPO wants many, SAC/TD3 few (one gradient
#: step per vector step).
DEFAULT_N_ENVS = {"ppo": 16, "sac": 4, "td3": 4}


class NormalizeActions(VecEnvWrapper):
    """Exposes a ``Box(-1, 1)`` action space and scales actions to the env's Box (as
    Gymnasium's ``RescaleAction``): ``a_env = low + (a + 1) / 2 * (high - low)``, after
    clipping ``a`` to [-1, 1]."""

    def __init__(self, venv: VecEnv):
        box = venv.action_space
        assert isinstance(box, spaces.Box) and np.all(np.isfinite(box.low)) and np.all(np.isfinite(box.high))
        self.low, self.high = box.low.astype(np.float64), box.high.astype(np.float64)
        unit = spaces.Box(-1.0, 1.0, shape=box.shape, dtype=np.float32)
        super().__init__(venv, action_space=unit)

    def step_async(self, actions: np.ndarray) -> None:
        a = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
        self.venv.step_async(self.low + (a + 1.0) * 0.5 * (self.high - self.low))

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        return self.venv.step_wait()


class ProgressBar(BaseCallback):
    """A tqdm progress bar over the timesteps, with the recent mean episode return and length
    (SB3's own ``progress_bar=True`` needs ``rich``)."""

    def __init__(self, total: int):
        super().__init__()
        self.total = total
        self.bar = None
        self._last = 0

    def _on_training_start(self) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(total=self.total, unit="step", unit_scale=True, dynamic_ncols=True, mininterval=1.0)
        self._last = self.model.num_timesteps

    def _on_step(self) -> bool:
        now = self.model.num_timesteps
        self.bar.update(now - self._last)
        self._last = now
        episodes = self.model.ep_info_buffer
        if episodes and self.n_calls % 50 == 0:
            ret = np.mean([e["r"] for e in episodes])
            length = np.mean([e["l"] for e in episodes])
            self.bar.set_postfix_str(f"ep_return={ret:.0f} ep_len={length:.0f}", refresh=False)
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


def make_env(args: argparse.Namespace, n_envs: int, seed: Optional[int], repeat: int = 1) -> VecEnv:
    """The task of ``--env-id``; with ``repeat`` > 1, each step holds the current for ``repeat``
    control periods (a ``repeat`` times longer control period, as many fewer steps)."""
    kwargs: dict[str, Any] = {}
    max_steps = args.max_episode_steps
    if repeat > 1:
        kwargs["control_period"] = args.control_period * repeat
        max_steps = -(-max_steps // repeat)
    return NormalizeActions(KrangVecEnv(n_envs, args.env_id, max_episode_steps=max_steps, seed=seed, **kwargs))


def make_model(args: argparse.Namespace, env: VecEnv):
    common: dict[str, Any] = dict(gamma=args.gamma, seed=args.seed, device=args.device, verbose=0)
    if args.learning_rate is not None:
        common["learning_rate"] = args.learning_rate
    if args.algo == "ppo":
        n_steps = args.n_steps
        batch = min(args.batch_size, n_steps * env.num_envs)
        return sb3.PPO(
            "MlpPolicy",
            env,
            n_steps=n_steps,
            batch_size=batch,
            n_epochs=10,
            gae_lambda=0.95,
            clip_range=0.2,
            ent_coef=0.0,
            use_sde=args.sde,
            sde_sample_freq=args.sde_sample_freq,
            policy_kwargs=dict(log_std_init=args.log_std_init),
            **common,
        )
    off_policy: dict[str, Any] = dict(
        buffer_size=1_000_000,
        learning_starts=min(10_000, args.timesteps // 10),
        batch_size=256,
        train_freq=1,
        gradient_steps=1,
        policy_kwargs=dict(net_arch=[256, 256]),
    )
    if args.algo == "sac":
        return sb3.SAC("MlpPolicy", env, **off_policy, **common)
    noise = NormalActionNoise(np.zeros(1), 0.1 * np.ones(1))
    return sb3.TD3("MlpPolicy", env, action_noise=noise, **off_policy, **common)


def rollout(env: VecEnv, act, n: int, max_steps: int, hold: int = 1) -> dict[str, np.ndarray]:
    """Runs env i's first episode for each of the n envs, computing a new action every
    ``hold`` steps (held in between); returns returns, lengths, falls."""
    obs = env.reset()
    returns = np.zeros(n)
    lengths = np.zeros(n, dtype=np.int64)
    fell = np.zeros(n, dtype=bool)
    running = np.ones(n, dtype=bool)
    for k in range(max_steps):
        if k % hold == 0:
            action = act(obs)
        obs, rewards, dones, infos = env.step(action)
        returns += np.where(running, rewards, 0.0)
        lengths += running
        for i in np.flatnonzero(dones & running):
            fell[i] = not infos[i]["TimeLimit.truncated"]
            running[i] = False
        if not running.any():
            break
    return {"return": returns, "length": lengths, "fell": fell}


def evaluate(args: argparse.Namespace, model, vecnormalize_path: str) -> str:
    n = args.eval_episodes
    max_steps = args.max_episode_steps
    control_period = args.control_period

    # The trained policy runs on the task itself (every control period a step), seeing the
    # observations normalised with the training statistics and holding its action for
    # --action-repeat periods, as in training.
    policy_env = VecNormalize.load(vecnormalize_path, make_env(args, n, args.eval_seed))
    policy_env.training = False
    policy_env.norm_reward = False
    policy = lambda o: model.predict(o, deterministic=True)[0]  # noqa: E731
    results = {"policy": rollout(policy_env, policy, n, max_steps, hold=args.action_repeat)}

    K = krang_env.lqr(*krang_env.linearize(), np.eye(4), 1.0)[0]  # (1, 4), u = -K x
    lqr_env = KrangVecEnv(n, args.env_id, max_episode_steps=max_steps, seed=args.eval_seed)
    limit = float(lqr_env.action_space.high[0])
    results["LQR"] = rollout(lqr_env, lambda o: np.clip(-(o.astype(np.float64) @ K.T), -limit, limit), n, max_steps)

    lines = [
        f"Evaluation on {args.env_id}: {n} episodes, seeds {args.eval_seed}..{args.eval_seed + n - 1}, "
        f"at most {max_steps} steps ({max_steps * control_period:g} s); return = sum of rewards in [0, 1] per step",
        "",
        f"| {'controller':<16} | {'acts every':>10} | {'mean return':>11} | {'std':>7} | {'fall rate':>9} | {'mean length':>11} |",
        f"|{'-' * 18}|{'-' * 12}|{'-' * 13}|{'-' * 9}|{'-' * 11}|{'-' * 13}|",
    ]
    rows = (
        (f"{args.algo.upper()} (trained)", args.action_repeat, results["policy"]),
        ("LQR (Q=I, R=1)", 1, results["LQR"]),
    )
    for name, every, r in rows:
        period = f"{every * control_period * 1e3:g} ms"
        length = f"{r['length'].mean() * control_period:.2f} s"
        lines.append(
            f"| {name:<16} | {period:>10} | {r['return'].mean():>11.1f} | {r['return'].std():>7.1f} | "
            f"{int(r['fell'].sum()):>4d}/{n:<4d} | {length:>11} |"
        )
    return "\n".join(lines)


def parse_args(argv: Optional[list[str]] = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--algo", choices=["ppo", "sac", "td3"], default="ppo")
    p.add_argument("--env-id", default="KrangBalance-v0", help="a registered Krang id")
    p.add_argument("--timesteps", type=int, default=300_000, help="total policy decisions (SB3 timesteps)")
    p.add_argument("--n-envs", type=int, default=None, help="envs in the batch (default: 16 for PPO, 4 for SAC/TD3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="output folder (default: runs/<algo>_<env-id>_s<seed>)")
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--learning-rate", type=float, default=None, help="default: SB3's per algorithm")
    p.add_argument("--n-steps", type=int, default=512, help="PPO: rollout steps per env")
    p.add_argument("--batch-size", type=int, default=256, help="PPO: minibatch size")
    p.add_argument("--log-std-init", type=float, default=-1.0, help="PPO: initial log std of the [-1, 1] actions")
    p.add_argument(
        "--sde",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="PPO: generalized state-dependent exploration (smooth exploration noise)",
    )
    p.add_argument("--sde-sample-freq", type=int, default=-1, help="PPO: resample the gSDE noise every N steps (-1: per rollout)")
    p.add_argument(
        "--action-repeat",
        type=int,
        default=10,
        help="the policy acts every K control periods (2 ms each), holding the current in between",
    )
    p.add_argument("--max-episode-steps", type=int, default=None, help="default: the id's registration (5000)")
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--eval-seed", type=int, default=10_000, help="env i of the evaluation is seeded eval_seed + i")
    p.add_argument("--device", default="cpu", help="torch device (an MLP this small is fastest on the CPU)")
    p.add_argument(
        "--torch-threads",
        type=int,
        default=1,
        help="torch CPU threads; for an MLP this small more threads only contend (on a 2-core "
        "machine, 2 threads made PPO ~30x slower than 1)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    for name in ("timesteps", "n_envs", "action_repeat", "eval_episodes", "torch_threads", "max_episode_steps"):
        value = getattr(args, name)
        if value is not None and value < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1, got {value}")
    if args.env_id not in krang_env.registration.VARIANTS:
        p.error(f"--env-id must be a Krang id, one of {sorted(krang_env.registration.VARIANTS)}")
    if args.n_envs is None:
        args.n_envs = DEFAULT_N_ENVS[args.algo]
    args.control_period = KrangVecEnv(1, args.env_id).task_config.control_period
    if args.max_episode_steps is None:
        args.max_episode_steps = gymnasium.spec(args.env_id).max_episode_steps or 5000
    if args.out is None:
        args.out = os.path.join("runs", f"{args.algo}_{args.env_id}_s{args.seed}")
    return args


def main(argv: Optional[list[str]] = None) -> None:
    args = parse_args(argv)
    import torch

    torch.set_num_threads(args.torch_threads)
    os.makedirs(args.out, exist_ok=True)
    env = VecMonitor(make_env(args, args.n_envs, args.seed, args.action_repeat))
    env = VecNormalize(env, norm_obs=True, norm_reward=(args.algo == "ppo"), gamma=args.gamma)
    model = make_model(args, env)
    print(
        f"Training {args.algo.upper()} on {args.env_id} for {args.timesteps} steps with {args.n_envs} envs "
        f"(seed {args.seed}, gamma {args.gamma}) -> {args.out}",
        flush=True,
    )
    start = time.perf_counter()
    callback = None if args.no_progress else ProgressBar(args.timesteps)
    model.learn(args.timesteps, callback=callback)
    train_s = time.perf_counter() - start
    model.save(os.path.join(args.out, "model.zip"))
    vecnormalize_path = os.path.join(args.out, "vecnormalize.pkl")
    env.save(vecnormalize_path)
    episodes = list(model.ep_info_buffer)
    summary = f"Trained {model.num_timesteps} steps in {train_s:.1f} s ({model.num_timesteps / train_s:.0f} steps/s)"
    if episodes:
        summary += (
            f"; last {len(episodes)} training episodes: mean return {np.mean([e['r'] for e in episodes]):.1f}, "
            f"mean length {np.mean([e['l'] for e in episodes]):.0f} steps"
        )
    print(summary, flush=True)
    start = time.perf_counter()
    table = evaluate(args, model, vecnormalize_path)
    table += f"\n\n(evaluation took {time.perf_counter() - start:.1f} s)"
    print("\n" + table)
    with open(os.path.join(args.out, "eval.txt"), "w") as f:
        f.write(summary + "\n\n" + table + "\n")
    env.close()


if __name__ == "__main__":
    main()
