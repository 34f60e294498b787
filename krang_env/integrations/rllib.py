"""RLlib on Krang: algorithm configs whose env runners step the native vector env, and RLlib
checkpoints as balancers with ``predict()``.

Each env runner of RLlib's new API stack builds its envs with ``gymnasium.make_vec(...,
num_envs=N, vectorization_mode=config.gym_env_vectorize_mode)``. With the mode
``"vector_entry_point"`` (:data:`NATIVE`) that is the vector entry point,
:class:`krang_env.envs.KrangBalanceVectorEnv`: the runner's N envs are stepped by one Rust
call. ``"sync"`` (:data:`SYNC`) gives Gymnasium's ``SyncVectorEnv`` of N single envs instead,
the baseline of ``benches/rllib_sampling.py``. The configs register the Krang id with RLlib
(:func:`training_env`) only to scale the training rewards (:func:`reward_scale`); the runner
still holds the native vector env, behind Gymnasium's ``TransformReward``.

A trained balancer is exported from its checkpoint to the folder layout of
:mod:`krang_env.learned` (``krang.json`` with ``"library": "rllib"``, and ``actor.npz``): the
RLlib module's deterministic actor as NumPy layers and the observation statistics of its
``MeanStdFilter``, checked against RLlib's own inference on random observations. The export
then loads with :func:`krang_env.learned.load` without Ray or torch, and enters
:func:`krang_env.evaluate` and ``krang-env compare`` beside LQR and the SB3 models.

Needs ``pip install "krang-env[rllib]"`` (Ray with RLlib, and torch).
"""

# Why one long file: everything here rests on one pinned RLlib API (configs, the env maker,
# checkpoint export), so a change of that API touches one file.

from __future__ import annotations

import json
import math
import os
import pickle
from collections.abc import Mapping
from functools import partial
from pathlib import Path
from typing import Any, Optional, Union

import gymnasium
import numpy as np

from krang_env.envs.registration import VARIANTS
from krang_env.integrations.ray_cluster import import_ray
from krang_env.learned import (
    ACTOR_FILE,
    SETTINGS_FILE,
    LearnedPolicy,
    ModelError,
    NumpyActor,
    Settings,
    torch_layer,
)
from krang_env.seeds import training_seed

__all__ = [
    "ALGORITHMS",
    "NATIVE",
    "SYNC",
    "algorithm_config",
    "env_classes",
    "export_checkpoint",
    "load_checkpoint",
    "reward_scale",
    "training_env",
    "training_env_config",
]

#: The RLlib algorithms the configs cover (continuous actions, new API stack).
ALGORITHMS = ("ppo", "sac")

#: ``gym_env_vectorize_mode`` that makes each runner hold the native vector env.
NATIVE = "vector_entry_point"

#: ``gym_env_vectorize_mode`` of Gymnasium's ``SyncVectorEnv`` over single envs.
SYNC = "sync"

#: The training reward of ``baselines/train_sb3.py``: the tilt weighed heavily, the current
#: lightly, so that a policy does not learn to stay quiet and fall.
TRAINING_REWARD = {"reward_state_weights": (2.0e4, 100.0, 10.0, 10.0), "reward_current_weight": 0.1}

#: PPO's initial log standard deviation of its actions in ``[-1, 1]``, as ``log_std_init`` of
#: the SB3 recipe: RLlib's 0 (a standard deviation of 50 A) knocks the robot over before a
#: policy can learn to hold it.
INITIAL_LOG_STD = -1.0

#: A module's actor must match RLlib's own inference to float32 rounding.
_EXPORT_TOLERANCE = 1e-5


def _check_env(env_id: str) -> None:
    if env_id not in VARIANTS:
        raise ValueError(f"env must be a Krang id ({', '.join(VARIANTS)}), got {env_id!r}")


def training_env_config(env_id: str) -> dict[str, Any]:
    """The task keywords training uses on ``env_id``: its registered ones are implied by the id,
    on top comes :data:`TRAINING_REWARD`."""
    _check_env(env_id)
    return {key: list(value) if isinstance(value, tuple) else value for key, value in TRAINING_REWARD.items()}


def _gamma(env_id: str) -> float:
    """A 1 s horizon at 2 ms decisions, 2 s at 20 ms: longer than the 0.5-1 s a fall takes."""
    return 0.998 if int(VARIANTS[env_id][0].get("action_repeat", 1)) == 1 else 0.99


def reward_scale(env_id: str) -> float:
    """The factor training multiplies the rewards by: ``(1 - gamma) / action_repeat``, so that
    a discounted return is at most about 1.

    The task's reward is up to 1 a control period, so returns reach hundreds; RLlib normalises
    advantages but not returns, and a critic starting near 0 would need most of a run to grow
    to them (the SB3 recipe normalises rewards with ``VecNormalize`` for the same reason)."""
    _check_env(env_id)
    return (1.0 - _gamma(env_id)) / int(VARIANTS[env_id][0].get("action_repeat", 1))


def training_env(env_id: str, scale: float, config: Mapping[str, Any]) -> Any:
    """The env creator RLlib's runners call for ``env_id`` (registered by
    :func:`algorithm_config`): with ``num_envs`` in ``config`` (the vector entry point), the
    native vector env, else one single env; either with its rewards times ``scale``, and its
    reset seeds moved into the training seeds (see :class:`_SeededApart`)."""
    from gymnasium.wrappers import TransformReward
    from gymnasium.wrappers.vector import TransformReward as TransformVectorReward

    kwargs = dict(config)
    if "num_envs" in kwargs:
        num_envs = int(kwargs.pop("num_envs"))
        native = gymnasium.make_vec(env_id, num_envs=num_envs, vectorization_mode=NATIVE, **kwargs)
        return _VectorSeededApart(TransformVectorReward(native, lambda rewards: rewards * scale))
    return _SeededApart(TransformReward(gymnasium.make(env_id, **kwargs), lambda reward: float(reward) * scale))


class _SeededApart(gymnasium.Wrapper):
    """A single training env that moves each seed RLlib resets it with, ``config.seed`` plus
    the runner's index, to :func:`~krang_env.seeds.training_seed` of it.

    Left as given, runner ``w`` of seed ``s`` would seed its env ``s + w``: an evaluation seed,
    so that its first training episode would be an evaluation episode. An unseeded reset
    (every later one) is passed on as it is."""

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None) -> Any:
        return self.env.reset(seed=None if seed is None else training_seed(int(seed), 1), options=options)


class _VectorSeededApart(gymnasium.vector.VectorWrapper):
    """:class:`_SeededApart` for a vector env: env ``i`` then gets the moved seed ``+ i``
    (Gymnasium's rule), all of them training seeds."""

    def reset(self, *, seed: Any = None, options: Optional[dict[str, Any]] = None) -> Any:
        # RLlib passes one int; a list of per-env seeds is a caller's own choice.
        if isinstance(seed, (int, np.integer)):
            seed = training_seed(int(seed), self.num_envs)
        return self.env.reset(seed=seed, options=options)


def _hyperparameters(algo: str, env_id: str) -> dict[str, Any]:
    """``config.training(...)`` of each algorithm: ``baselines/hyperparams``' settings where RLlib
    has the same knob (gamma, GAE lambda, learning rate, batch, epochs)."""
    repeat = int(VARIANTS[env_id][0].get("action_repeat", 1))
    gamma = _gamma(env_id)
    if algo == "ppo":
        return {
            "gamma": gamma,
            "lambda_": 0.98 if repeat == 1 else 0.95,
            "lr": 3e-4,
            "clip_param": 0.2,
            "entropy_coeff": 0.0,
            "train_batch_size_per_learner": 8192 if repeat == 1 else 4096,
            "minibatch_size": 256,
            "num_epochs": 10,
            # RLlib's default clip of the value loss, at 10, is for unscaled returns.
            "vf_clip_param": math.inf,
        }
    return {
        "gamma": gamma,
        "actor_lr": 3e-4,
        "critic_lr": 3e-4,
        "alpha_lr": 3e-4,
        "train_batch_size_per_learner": 256,
        "num_steps_sampled_before_learning_starts": 10_000,
        "replay_buffer_config": {"type": "PrioritizedEpisodeReplayBuffer", "capacity": 1_000_000},
    }


def observation_filter(*_: Any, **__: Any) -> Any:
    """The env-to-module connector of the configs: RLlib's running ``MeanStdFilter`` of the
    observations, as ``VecNormalize`` in the SB3 recipe (RLlib calls it with the env, or the
    env, spaces and device, by version)."""
    from ray.rllib.connectors.env_to_module import MeanStdFilter

    return MeanStdFilter()


def _initial_exploration(algorithm: Any, **_: Any) -> None:
    """``on_algorithm_init`` of the PPO configs: set the free log std of the policy head to
    :data:`INITIAL_LOG_STD` on the learners, then send the weights to the env runners."""

    def set_log_std(learner: Any) -> None:
        import torch
        from ray.rllib.core import DEFAULT_MODULE_ID

        with torch.no_grad():
            learner.module[DEFAULT_MODULE_ID].pi.log_std.fill_(INITIAL_LOG_STD)

    algorithm.learner_group.foreach_learner(set_log_std)
    algorithm.env_runner_group.sync_weights(from_worker_or_learner_group=algorithm.learner_group, inference_only=True)


def algorithm_config(
    algo: str,
    env_id: str = "KrangBalance-v0",
    num_env_runners: int = 1,
    num_envs_per_env_runner: int = 1,
    env_config: Optional[Mapping[str, Any]] = None,
    seed: Optional[int] = None,
    vectorize_mode: str = NATIVE,
    hiddens: tuple[int, ...] = (64, 64),
) -> Any:
    """An RLlib ``AlgorithmConfig`` (new API stack, torch) for ``algo`` on ``env_id``.

    Args:
        algo: ``"ppo"`` or ``"sac"``.
        env_id: a Krang id (:data:`krang_env.envs.registration.VARIANTS`).
        num_env_runners: remote env runners (0: sample in the driver).
        num_envs_per_env_runner: envs each runner steps as one vector env.
        env_config: task keywords for every env (default :func:`training_env_config`).
        seed: RLlib's seed (module init, env seeds); ``None``: unseeded.
        vectorize_mode: :data:`NATIVE` (``KrangBalanceVectorEnv``) or :data:`SYNC`
            (``SyncVectorEnv`` of single envs).
        hiddens: hidden layer widths of the actor and critic MLPs (tanh).

    Raises:
        ValueError: an unknown algorithm, env id or mode, or counts out of range.
        ImportError: RLlib is not installed (with the install hint).
    """
    algo = str(algo).lower()
    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {', '.join(ALGORITHMS)}, got {algo!r}")
    _check_env(env_id)
    for name, value, low in (
        ("num_env_runners", num_env_runners, 0),
        ("num_envs_per_env_runner", num_envs_per_env_runner, 1),
    ):
        if not isinstance(value, int) or isinstance(value, bool) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    if vectorize_mode not in (NATIVE, SYNC):
        raise ValueError(f"vectorize_mode must be {NATIVE!r} or {SYNC!r}, got {vectorize_mode!r}")
    import_ray("training with RLlib")
    from ray import tune
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.algorithms.sac import SACConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    # Under the id itself, so that checkpoints name the Krang id; RLlib's runners then call
    # the creator through the vector entry point (or, in the sync mode, once per env).
    tune.register_env(env_id, partial(training_env, env_id, reward_scale(env_id)))
    config = (PPOConfig if algo == "ppo" else SACConfig)()
    config.environment(env_id, env_config=dict(training_env_config(env_id) if env_config is None else env_config))
    config.env_runners(
        num_env_runners=num_env_runners,
        num_envs_per_env_runner=num_envs_per_env_runner,
        gym_env_vectorize_mode=vectorize_mode,
        env_to_module_connector=observation_filter,
        num_cpus_per_env_runner=1,
    )
    if algo == "ppo":
        # A state-independent exploration noise that starts at INITIAL_LOG_STD.
        config.rl_module(
            model_config=DefaultModelConfig(fcnet_hiddens=list(hiddens), fcnet_activation="tanh", free_log_std=True)
        )
        config.callbacks(on_algorithm_init=_initial_exploration)
    else:
        config.rl_module(model_config=DefaultModelConfig(fcnet_hiddens=list(hiddens), fcnet_activation="tanh"))
    config.training(**_hyperparameters(algo, env_id))
    if seed is not None:
        config.debugging(seed=int(seed))
    return config


def env_classes(algo: Any) -> list[str]:
    """The class name of the (unwrapped) vector env that each remote env runner of a built
    ``Algorithm`` holds (the local runner's where there are no remote ones)."""
    names = algo.env_runner_group.foreach_env_runner(
        lambda runner: type(runner.env.unwrapped).__name__, local_env_runner=algo.config.num_env_runners == 0
    )
    return [str(name) for name in names]


# --- checkpoints --------------------------------------------------------------------------


def _checkpoint_config(path: Path) -> tuple[str, dict[str, Any]]:
    """The algorithm's name (``"ppo"``) and the config (as a dict) of an RLlib checkpoint."""
    ctor = path / "class_and_ctor_args.pkl"
    if not ctor.is_file():
        raise ModelError(f"{path}: not an RLlib checkpoint (no class_and_ctor_args.pkl)")
    try:
        with open(ctor, "rb") as f:
            saved = pickle.load(f)  # noqa: S301 - a checkpoint is trusted code, as RLlib treats it
        config = saved["ctor_args_and_kwargs"][0][0]
        algo = saved["class"].__name__.lower()
        if not isinstance(config, dict):
            config = config.to_dict()
    except Exception as exc:  # whatever unpickling a damaged or foreign file raises
        raise ModelError(f"{path}: unreadable RLlib checkpoint ({type(exc).__name__}: {exc})") from None
    return algo, config


def _module_actor(module: Any, algo: str) -> NumpyActor:
    """The deterministic actor of a default RLlib torch module as NumPy layers: the actor
    encoder's MLP, the policy head's rows that give the Gaussian's mean, and for SAC the tanh
    that squashes it."""
    if algo == "ppo":
        encoder = module.encoder.actor_encoder if hasattr(module.encoder, "actor_encoder") else module.encoder
    else:
        encoder = module.pi_encoder.actor_encoder if hasattr(module.pi_encoder, "actor_encoder") else module.pi_encoder
    layers: list[Any] = []
    for part in (encoder, module.pi):
        # RLlib's MLPs are Sequentials inside wrappers: their leaves in order are the forward
        # pass (and the export is checked against RLlib's own inference).
        for leaf in (m for m in part.modules() if not list(m.children())):
            layer = torch_layer(leaf)
            if layer is None:
                raise ModelError(
                    f"the RLlib module has a {type(leaf).__name__} layer, which the export cannot translate"
                )
            if layer:
                layers.append(layer)
    kind, weight, bias = layers[-1]
    # The head gives the mean (then, unless the log std is a free parameter, the log std) per
    # action dimension; the deterministic action is the mean.
    layers[-1] = (kind, weight[:, :1].copy(), bias[:1].copy())
    if algo == "sac":  # the squashed Gaussian's mode
        layers.append(("tanh",))
    return NumpyActor(layers)


def _rllib_actions(module: Any, normalized: np.ndarray) -> np.ndarray:
    """RLlib's deterministic actions in ``[-1, 1]`` for normalised observations (its own
    inference, for checking the export)."""
    import torch
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.distribution.torch.torch_distribution import TorchSquashedGaussian

    with torch.no_grad():
        out = module.forward_inference({Columns.OBS: torch.from_numpy(normalized)})
        dist = module.get_inference_action_dist_cls().from_logits(out[Columns.ACTION_DIST_INPUTS])
        actions = dist.to_deterministic().sample()
        if isinstance(dist, TorchSquashedGaussian):
            # RLlib's deterministic SAC action is the Gaussian's mean before the squashing
            # (clipped to the range on the env side); the policy SAC learned acts through the
            # tanh, as SB3's SAC and the export do.
            actions = torch.tanh(actions)
    return np.clip(actions.cpu().numpy().astype(np.float64), -1.0, 1.0)


def _filter_statistics(path: Path) -> Optional[tuple[tuple[float, ...], tuple[float, ...], float]]:
    """``(mean, std + RLlib's small number, clip)`` of the checkpoint's ``MeanStdFilter`` (which
    maps ``x`` to ``clip((x - mean) / (std + small number))``), or ``None`` without one."""
    from ray.rllib.utils.filter import RunningStat
    from ray.rllib.utils.numpy import SMALL_NUMBER

    state_file = path / "env_runner" / "env_to_module_connector" / "MeanStdFilter" / "state.pkl"
    if not state_file.is_file():
        return None
    try:
        with open(state_file, "rb") as f:
            state = pickle.load(f)  # noqa: S301 - see _checkpoint_config
        (agent,) = state.values()
        (stats,) = agent["running_stats"]
        running = RunningStat.from_state(stats)
        clip = float(agent["clip_by_value"] or math.inf)
    except Exception as exc:  # a damaged state, or a filter over other observations
        raise ModelError(f"{state_file}: unreadable observation filter ({type(exc).__name__}: {exc})") from None
    mean = tuple(float(v) for v in np.asarray(running.mean, dtype=np.float64).reshape(-1))
    scale = tuple(float(v) + SMALL_NUMBER for v in np.asarray(running.std, dtype=np.float64).reshape(-1))
    return mean, scale, clip


def load_checkpoint(path: Union[str, os.PathLike], name: Optional[str] = None) -> LearnedPolicy:
    """A balancer from an RLlib checkpoint (``Algorithm.save_to_path`` of a config from
    :func:`algorithm_config`): the module's deterministic actor behind its observation filter,
    actions of 1 scaled to the env's current limit, decisions held for the id's
    ``action_repeat``. Needs Ray and torch, but no running Ray.

    A checkpoint is pickles, and this unpickles them, **which runs code from them: load only a
    checkpoint from a source you trust.** Its export (:func:`export_checkpoint`) loads
    without any.

    Raises:
        ModelError: not an RLlib checkpoint, a checkpoint of another env or algorithm, or a
            module the export cannot translate (the message names the path).
    """
    path = Path(os.fspath(path)).resolve()  # RLlib reads a relative path as a URI
    import_ray("loading an RLlib checkpoint")
    algo, config = _checkpoint_config(path)
    env = config.get("env")
    env_id = env if isinstance(env, str) else repr(env)
    if env_id not in VARIANTS:
        raise ModelError(f"{path}: a checkpoint of env {env_id!r}, not of a Krang id ({', '.join(VARIANTS)})")
    if algo not in ALGORITHMS:
        raise ModelError(f"{path}: a checkpoint of {algo!r}, not of {' or '.join(ALGORITHMS)}")
    from ray.rllib.core.rl_module.rl_module import RLModule

    module_path = path / "learner_group" / "learner" / "rl_module" / "default_policy"
    try:
        module = RLModule.from_checkpoint(module_path)
    except Exception as exc:  # a missing or damaged component
        raise ModelError(f"{path}: cannot load its RLlib module ({type(exc).__name__}: {exc})") from None
    obs_shape = getattr(module.observation_space, "shape", None)
    act_shape = getattr(module.action_space, "shape", None)
    if obs_shape != (4,) or act_shape != (1,):
        raise ModelError(f"{path}: a module for other spaces (observations {obs_shape}, actions {act_shape})")
    statistics = _filter_statistics(path)
    env_kwargs = dict(config.get("env_config") or {})
    from krang_env.envs.task import build_task_config

    task = build_task_config("load_checkpoint", {**VARIANTS[env_id][0], **env_kwargs}, None)
    if task.max_current is None:
        raise ModelError(f"{path}: trained without a current limit; the export scales actions to the limit")
    actor = _module_actor(module, algo)
    mean = var = None
    clip_obs = 10.0
    if statistics is not None:
        mean, scale, clip_obs = statistics
        # LearnedPolicy divides by sqrt(var + epsilon): with epsilon 0, var = scale**2 is
        # MeanStdFilter's divisor.
        var = tuple(s * s for s in scale)
    settings = Settings(
        algo=algo,
        env_id=env_id,
        env_kwargs={k: list(v) if isinstance(v, tuple) else v for k, v in env_kwargs.items()},
        action_repeat=int(VARIANTS[env_id][0].get("action_repeat", 1)),
        action_scale=float(task.max_current),
        obs_mean=mean,
        obs_var=var,
        clip_obs=clip_obs,
        epsilon=0.0,
        training={"checkpoint": str(path), "seed": config.get("seed")},
        library="rllib",
    )
    policy = LearnedPolicy(None, settings, name=name, actor=actor)
    rng = np.random.default_rng(0)
    probe = policy.normalize(rng.normal(0.0, 0.3, size=(256, 4)))
    expected = _rllib_actions(module, probe)
    got = actor(probe).astype(np.float64)
    if not np.allclose(got, expected, atol=_EXPORT_TOLERANCE, rtol=0.0):
        worst = float(np.max(np.abs(got - expected)))
        raise ModelError(f"{path}: the exported actor differs from RLlib's inference by {worst:.3g}")
    return policy


def export_checkpoint(
    path: Union[str, os.PathLike], folder: Union[str, os.PathLike], training: Optional[Mapping[str, Any]] = None
) -> LearnedPolicy:
    """Write the balancer of an RLlib checkpoint to ``folder`` (``krang.json`` and
    ``actor.npz``, loadable by :func:`krang_env.learned.load` without Ray or torch), with
    ``training`` (a record of the run) merged into its settings. Returns the policy."""
    policy = load_checkpoint(path)
    out = Path(os.fspath(folder))
    out.mkdir(parents=True, exist_ok=True)
    settings = policy.settings
    document = settings.to_json()
    document["training"] = {**settings.training, **dict(training or {})}
    assert policy._actor is not None
    policy._actor.save(out / ACTOR_FILE)
    (out / SETTINGS_FILE).write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
    return policy
