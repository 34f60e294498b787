"""Training a learned balancer for Krang with Stable-Baselines3, from zoo hyperparameters: the
recipe behind ``baselines/train_sb3.py``, which only supplies its folder of hyperparameter
files.

The N envs of ``n_envs`` are one native :class:`krang_env.integrations.sb3.KrangVecEnv`,
stepped by one Rust call, wrapped as the zoo would wrap Gymnasium envs::

    KrangVecEnv(**env_kwargs) -> NormalizeActions -> VecMonitor [-> VecFrameStack] -> VecNormalize

``NormalizeActions`` is the zoo file's ``RescaleAction`` wrapper for a VecEnv: the policy acts in
``[-1, 1]``, an action of 1 is the task's current limit. An entry's ``frame_stack: k`` (the
zoo's key) stacks the k latest observations, and the model's ``krang.json`` records it as
``observation_history``. The stack goes under ``VecNormalize`` (the zoo puts it above): SB3's
off-policy algorithms store the observations from before the normalisation in their replay
buffer, and those must be the stacks the policy acts on.

``--out`` receives ``krang.json`` (the algorithm, the env id and keywords, the observation
statistics, the action scale and a record of the run, so that :func:`krang_env.learned.load`
can never apply the wrong scaling or decision period) and ``actor.npz`` (the deterministic
actor as NumPy layers, checked against SB3's ``predict``): what ``load`` reads, with nothing
unpickled. ``model.zip`` and ``vecnormalize.pkl`` are there to resume training with SB3
(``--init-from``); they are pickles, which run code when loaded, so resume only from a folder
from a source you trust. ``eval.json`` then holds the saved policy's result on
``--eval-episodes`` seeded nominal episodes of the task, beside LQR's on the same episodes.
"""

# Why one long file: the trainer's arguments and its one main are the recipe; splitting them
# would separate each option from where it acts.

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path
from typing import Any, Optional

import numpy as np
import stable_baselines3 as sb3
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecFrameStack, VecMonitor, VecNormalize

from krang_env._core import VERSION
from krang_env.arguments import ArgumentParser
from krang_env.envs.registration import VARIANTS
from krang_env.integrations.sb3.export import VECNORMALIZE_FILE, actor_of
from krang_env.integrations.sb3.residual import ResidualActions, zero_last_layer
from krang_env.integrations.sb3.smoothness import NORMS, SmoothCurrent
from krang_env.integrations.sb3.vec_env import KrangVecEnv
from krang_env.learned import ACTOR_FILE, MODEL_FILE, SETTINGS_FILE, Settings, read_settings
from krang_env.learned.residual import REFERENCES, reference_policy
from krang_env.outputs import atomic_file
from krang_env.seeds import TRAINING_REPORT, VALIDATION, check_within, training_seed
from krang_env.training.hyperparams import (
    RUN_KEYS,
    check_wrappers,
    frame_stack,
    overrides,
    read_hyperparams,
    read_literal,
)
from krang_env.training.selection import CRITERION, LearningCurve, evaluate_saved

ALGORITHMS = ("ppo", "sac", "td3")


class NormalizeActions(VecEnvWrapper):
    """Gymnasium's ``RescaleAction(env, -1, 1)`` for a VecEnv: the policy acts in ``Box(-1, 1)``;
    ``a`` is clipped to it and mapped to ``low + (a + 1) / 2 * (high - low)`` of the env's Box."""

    def __init__(self, venv: VecEnv):
        box = venv.action_space
        if not (isinstance(box, spaces.Box) and np.all(np.isfinite(box.low)) and np.all(np.isfinite(box.high))):
            raise ValueError(f"NormalizeActions needs a bounded Box action space, got {box}")
        self.low, self.high = box.low.astype(np.float64), box.high.astype(np.float64)
        super().__init__(venv, action_space=spaces.Box(-1.0, 1.0, shape=box.shape, dtype=np.float32))

    def step_async(self, actions: np.ndarray) -> None:
        a = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
        self.venv.step_async(self.low + (a + 1.0) * 0.5 * (self.high - self.low))

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        return self.venv.step_wait()


def wrap(
    native: VecEnv,
    params: dict[str, Any],
    residual: Optional[tuple[str, float]] = None,
    smoothness: float = 0.0,
    smoothness_norm: str = "squared",
    history: int = 1,
) -> VecNormalize:
    """``native`` wrapped as the zoo file asks: actions in [-1, 1], episode statistics, with
    ``history`` > 1 a ``VecFrameStack`` of that many observations, and ``VecNormalize`` with
    the file's ``normalize`` settings and ``gamma``. With ``residual``
    (a reference's name and the correction's scale in A), an action adds ``scale * a`` to the
    reference's current instead of standing for ``a`` times the limit. A ``smoothness`` > 0
    charges the training reward for changes of the applied current (:class:`SmoothCurrent`,
    in ``smoothness_norm``); the episode statistics then report the charged return."""
    normalize = read_literal(params.get("normalize", False), "normalize")
    normalize = (
        {"norm_obs": True, "norm_reward": True}
        if normalize is True
        else dict(normalize or {"norm_obs": False, "norm_reward": False})
    )
    actions: VecEnv = (
        NormalizeActions(native)
        if residual is None
        else ResidualActions(native, reference_policy(residual[0]), residual[1])
    )
    return VecNormalize(
        stacked(VecMonitor(smooth(actions, native, smoothness, smoothness_norm)), history),
        gamma=float(params.get("gamma", 0.99)),
        **normalize,
    )


def stacked(env: VecEnv, history: int) -> VecEnv:
    """``env`` with SB3's ``VecFrameStack`` of ``history`` observations (none at 1)."""
    return env if history == 1 else VecFrameStack(env, history)


def current_limit(native: VecEnv) -> float:
    """The current an action of 1 stands for, A: the high end of the native env's Box."""
    box = native.action_space
    assert isinstance(box, spaces.Box)
    return float(box.high[0])


def smooth(env: VecEnv, native: VecEnv, weight: float, norm: str = "squared") -> VecEnv:
    """``env`` with the smoothness term of ``weight`` and ``norm`` on the training reward
    (none at 0)."""
    return env if weight == 0 else SmoothCurrent(env, weight, current_limit(native), norm)


def make_model(algo: str, env: VecEnv, params: dict[str, Any], args: argparse.Namespace):
    """The SB3 algorithm with the file's hyperparameters (the zoo's conventions for
    ``policy_kwargs`` strings, ``train_freq`` lists and ``noise_type``/``noise_std``)."""
    kwargs = {k: v for k, v in params.items() if k not in RUN_KEYS}
    if "policy_kwargs" in kwargs:
        kwargs["policy_kwargs"] = read_literal(kwargs["policy_kwargs"], "policy_kwargs")
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    if params.get("noise_type") is not None:
        if params["noise_type"].strip() != "normal":
            raise SystemExit(f"train_sb3.py: noise_type {params['noise_type']!r} is not supported (use 'normal')")
        n_actions = int(np.prod(env.action_space.shape or (1,)))
        kwargs["action_noise"] = NormalActionNoise(np.zeros(n_actions), float(params["noise_std"]) * np.ones(n_actions))
    algorithm = getattr(sb3, algo.upper())
    return algorithm(
        params.get("policy", "MlpPolicy"),
        env,
        seed=args.seed,
        device=args.device,
        verbose=0,
        tensorboard_log=args.tensorboard_log,
        **kwargs,
    )


def resume(args: argparse.Namespace, env: VecEnv, params: dict[str, Any], history: int) -> tuple[VecNormalize, Any]:
    """The model and observation statistics of ``--init-from`` on the new ``env``, training
    on with the hyperparameters it was trained with (a fine-tune: the file's entry for the
    new env only sets the env, its timesteps and its wrappers, and its ``frame_stack`` must be
    the model's). This unpickles the folder's ``model.zip`` and ``vecnormalize.pkl``, which
    runs code from them: ``--init-from`` is the request to, for a folder the user trusts."""
    folder = args.init_from
    settings = read_settings(folder)
    if settings.algo != args.algo:
        raise SystemExit(
            f"train_sb3.py: --init-from {folder} holds a {settings.algo.upper()} model, not {args.algo.upper()}"
        )
    if settings.observation_history != history:
        raise SystemExit(
            f"train_sb3.py: --init-from {folder} sees {settings.observation_history} observations at once, "
            f"the entry's frame_stack {history}"
        )
    normalized = VecNormalize.load(str(folder / VECNORMALIZE_FILE), stacked(env, history))
    normalized.training = True
    algorithm = getattr(sb3, args.algo.upper())
    model = algorithm.load(
        folder / MODEL_FILE, env=normalized, device=args.device, tensorboard_log=args.tensorboard_log
    )
    model.set_random_seed(args.seed)
    return normalized, model


def settings_of(
    args: argparse.Namespace, env: VecNormalize, params: dict[str, Any], training: dict[str, Any]
) -> Settings:
    """The ``krang.json`` of the trained model, from the ``VecNormalize`` it trains in."""
    native = env.unwrapped
    assert isinstance(native, KrangVecEnv)
    seen = env.observation_space.shape
    assert seen is not None and len(seen) == 1
    # One Box observation: a single RunningMeanStd (a Dict space would give one per key).
    rms: Any = env.obs_rms if env.norm_obs else None
    return Settings(
        algo=args.algo,
        env_id=args.env,
        env_kwargs=dict(params.get("env_kwargs") or {}),
        action_repeat=int(native.task_config.action_repeat),
        action_scale=current_limit(native) if args.residual is None else float(args.residual_scale),
        obs_mean=None if rms is None else tuple(float(v) for v in rms.mean),
        obs_var=None if rms is None else tuple(float(v) for v in rms.var),
        clip_obs=float(env.clip_obs),
        epsilon=float(env.epsilon),
        training=training,
        residual=None if args.residual is None else {"reference": args.residual},
        # What the model sees: 4 observations per step of the stack under the normalisation.
        observation_history=seen[0] // 4,
    )


def parse_args(argv: Optional[list[str]] = None, hyperparams: Optional[Path] = None) -> argparse.Namespace:
    """The trainer's arguments; ``hyperparams`` is the folder of ``<algo>.yml`` files that
    ``--conf-file`` defaults to (without it, ``--conf-file`` is required)."""
    p = ArgumentParser(
        prog="train_sb3.py",
        description="Train a learned balancer for Krang with Stable-Baselines3, from the zoo hyperparameters.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--algo", choices=ALGORITHMS, default="ppo", help="the SB3 algorithm")
    p.add_argument(
        "--env", default="KrangBalance-v0", help="a registered Krang id (an entry of the hyperparameter file)"
    )
    p.add_argument(
        "--conf-file",
        type=Path,
        default=None,
        help="zoo hyperparameter file [default: <algo>.yml of the trainer's hyperparameter folder]",
    )
    p.add_argument("--seed", type=int, default=0, help="training seed (env i of the batch is seeded seed + i)")
    p.add_argument("-n", "--n-timesteps", type=int, default=-1, help="override the file's n_timesteps (-1: keep)")
    p.add_argument("--n-envs", type=int, default=-1, help="override the file's n_envs (-1: keep)")
    p.add_argument(
        "--hyperparams",
        nargs="+",
        default=[],
        metavar="KEY:VALUE",
        help="override entries of the file, as the zoo's --hyperparams (values in YAML: use_sde:False, "
        "gamma:0.99, 'env_kwargs:{}')",
    )
    p.add_argument(
        "--init-from",
        type=Path,
        default=None,
        help="start from a trained balancer's folder (its weights and observation statistics) instead of from "
        "scratch; this unpickles its model.zip and vecnormalize.pkl, which runs code from them: only for a folder "
        "from a source you trust",
    )
    p.add_argument(
        "--residual",
        choices=sorted(REFERENCES),
        default=None,
        help="train a correction on this reference (lqr: Q = I; tuned: the tuned reference): the current is the "
        "reference's plus --residual-scale times the action, and training starts at the reference",
    )
    p.add_argument("--residual-scale", type=float, default=5.0, help="the correction's authority with --residual, A")
    p.add_argument(
        "--smoothness",
        type=float,
        default=0.0,
        help="charge the training reward weight * (du / current limit)^2 per step for each change du of the "
        "applied current, or weight * |du| / current limit with --smoothness-norm absolute (a CAPS-style "
        "smoothness term; 0: none); evaluations use the task's reward",
    )
    p.add_argument(
        "--smoothness-norm",
        choices=NORMS,
        default="squared",
        help="the norm of the change --smoothness charges (absolute: CAPS's own) [default: squared]",
    )
    p.add_argument("--out", type=Path, default=None, help="output folder [default: runs/<algo>_<env>_s<seed>]")
    p.add_argument(
        "--tensorboard-log", default=None, help="TensorBoard log folder (needs tensorboard); none if not given"
    )
    p.add_argument(
        "--save-freq", type=int, default=-1, help="checkpoint every N timesteps into <out>/checkpoints (-1: none)"
    )
    p.add_argument(
        "--eval-episodes", type=int, default=100, help="seeded nominal episodes for the final evaluation (0: skip)"
    )
    p.add_argument(
        "--eval-freq",
        type=int,
        default=-1,
        help="also evaluate every N timesteps, for the learning curve in eval.json (-1: never)",
    )
    p.add_argument(
        "--eval-seed",
        type=int,
        default=TRAINING_REPORT.start,
        help="evaluation episode i is seeded eval-seed + i (within the training report's seeds)",
    )
    p.add_argument(
        "--validation-episodes",
        type=int,
        default=64,
        help="episodes of the training task, on the validation seeds, per checkpoint of --eval-freq",
    )
    p.add_argument(
        "--keep",
        choices=("best", "final"),
        default="best",
        help=f"with --eval-freq, save the best validated checkpoint ({CRITERION}) or the final one",
    )
    p.add_argument("--device", default="cpu", help="torch device (an MLP this small is fastest on the CPU)")
    p.add_argument(
        "--torch-threads", type=int, default=1, help="torch CPU threads (more only contend for MLPs this small)"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    if args.env not in VARIANTS:
        p.error(f"--env must be a Krang id, one of {', '.join(sorted(VARIANTS))}")
    for name in ("torch_threads",):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    if args.eval_episodes < 0:
        p.error("--eval-episodes must be >= 0")
    try:
        check_within(TRAINING_REPORT, args.eval_seed, max(args.eval_episodes, 1), "--eval-seed")
        check_within(VALIDATION, VALIDATION.start, args.validation_episodes, "--validation-episodes")
    except ValueError as exc:
        p.error(str(exc))
    if args.residual is not None and args.init_from is not None:
        p.error("--residual starts a correction from zero; it does not combine with --init-from")
    if not (np.isfinite(args.smoothness) and args.smoothness >= 0):
        p.error(f"--smoothness must be a finite weight >= 0, got {args.smoothness}")
    if not (np.isfinite(args.residual_scale) and args.residual_scale > 0):
        p.error(f"--residual-scale must be a current > 0 A, got {args.residual_scale}")
    if args.conf_file is None and hyperparams is None:
        p.error("--conf-file is required (no folder of hyperparameter files was given)")
    if args.conf_file is None:
        assert hyperparams is not None
        args.conf_file = hyperparams / f"{args.algo}.yml"
    args.out = args.out or Path("runs") / f"{args.algo}_{args.env}_s{args.seed}"
    return args


def main(argv: Optional[list[str]] = None, hyperparams: Optional[Path] = None) -> None:
    """Trains as the arguments say (see :func:`parse_args`) and writes the balancer's folder."""
    args = parse_args(argv, hyperparams)
    params = read_hyperparams(args.conf_file, args.env)
    params.update(overrides(args.hyperparams))
    check_wrappers(params.get("env_wrapper"), args.conf_file)
    history = frame_stack(params, args.conf_file)
    if args.n_timesteps > 0:
        params["n_timesteps"] = args.n_timesteps
    if args.n_envs > 0:
        params["n_envs"] = args.n_envs
    timesteps, n_envs = int(float(params["n_timesteps"])), int(params.get("n_envs", 1))

    import torch

    torch.set_num_threads(args.torch_threads)
    args.out.mkdir(parents=True, exist_ok=True)
    # Training episodes are seeded apart from every evaluation, tuning and validation seed.
    first_seed = training_seed(args.seed, n_envs)
    native = KrangVecEnv(n_envs, args.env, seed=first_seed, **dict(params.get("env_kwargs") or {}))
    if args.init_from is None:
        residual = None if args.residual is None else (args.residual, args.residual_scale)
        env = wrap(native, params, residual, args.smoothness, args.smoothness_norm, history)
        model = make_model(args.algo, env, params, args)
        if args.residual is not None:
            # The correction starts at exactly zero: training starts at the reference.
            zero_last_layer(model)
    else:
        env, model = resume(
            args,
            VecMonitor(smooth(NormalizeActions(native), native, args.smoothness, args.smoothness_norm)),
            params,
            history,
        )
    callbacks: list[BaseCallback] = []
    curve = None
    if args.eval_freq > 0:
        curve = LearningCurve(
            args.env, lambda vec: settings_of(args, vec, params, {}), args.eval_freq, args.validation_episodes
        )
        callbacks.append(curve)
    if args.save_freq > 0:
        # CheckpointCallback counts calls, one per vector step of n_envs timesteps.
        every = max(args.save_freq // n_envs, 1)
        callbacks.append(
            CheckpointCallback(every, str(args.out / "checkpoints"), name_prefix=args.algo, save_vecnormalize=True)
        )
    print(
        f"Training {args.algo.upper()} on {args.env} for {timesteps} steps with {n_envs} envs "
        f"(seed {args.seed}, {args.conf_file}) -> {args.out}",
        flush=True,
    )
    start = time.perf_counter()
    model.learn(timesteps, callback=callbacks or None, progress_bar=not args.no_progress)
    train_s = time.perf_counter() - start
    final_timesteps = int(model.num_timesteps)
    if curve is not None and args.keep == "best":
        curve.restore_best()
    model.save(args.out / MODEL_FILE)
    env.save(str(args.out / VECNORMALIZE_FILE))
    episodes = list(model.ep_info_buffer)
    training = {
        "seed": args.seed,
        "timesteps": int(model.num_timesteps),
        "n_envs": n_envs,
        "wall_s": round(train_s, 1),
        "steps_per_s": round(model.num_timesteps / train_s),
        "hyperparams": {k: v for k, v in params.items()},
        "conf_file": args.conf_file.name,
        "init_from": None if args.init_from is None else str(args.init_from),
        "smoothness": args.smoothness,
        "smoothness_norm": args.smoothness_norm,
        "last_training_episodes": {
            "count": len(episodes),
            "mean_return": float(np.mean([e["r"] for e in episodes])) if episodes else None,
            "mean_length": float(np.mean([e["l"] for e in episodes])) if episodes else None,
        },
        "versions": {
            "krang_env": VERSION,
            "stable_baselines3": sb3.__version__,
            "torch": torch.__version__,
            "python": platform.python_version(),
        },
    }
    settings = settings_of(args, env, params, training)
    # What load() reads: the settings as JSON and the actor as arrays, no pickle.
    actor_of(model, settings, args.out / MODEL_FILE).save(args.out / ACTOR_FILE)
    with atomic_file(args.out / SETTINGS_FILE) as f:
        json.dump(settings.to_json(), f, indent=2)
    env.close()
    print(
        f"Trained {model.num_timesteps} steps in {train_s:.1f} s ({model.num_timesteps / train_s:.0f} steps/s)",
        flush=True,
    )
    if args.eval_episodes:
        result = evaluate_saved(args.out, args.eval_episodes, args.eval_seed)
        if curve is not None:
            result["validation"] = {
                "scenario": curve.scenario.name,
                "episodes": args.validation_episodes,
                "seeds": [VALIDATION.start, VALIDATION.start + args.validation_episodes - 1],
                "criterion": CRITERION,
                "kept": args.keep,
                "best": curve.best,
                "final_timesteps": final_timesteps,
            }
            result["learning_curve"] = curve.points
            result["first_full_success"] = curve.first_full_success()
        with atomic_file(args.out / "eval.json") as f:
            json.dump(result, f, indent=2)
        for label in ("policy", "LQR"):
            r = result[label]
            print(
                f"{label:>7}: {r['success_rate']:.0%} of {args.eval_episodes} nominal episodes up, "
                f"mean cost {r['cost_mean']:.4f}"
            )
