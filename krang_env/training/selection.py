"""Honest selection while training: checkpoints validated on seeds of their own, the learning
curve of success and cost, the best checkpoint kept by a stated criterion, and the final
evaluation of a saved model beside LQR.

The validation episodes are the training task as registered (its own draws of starts, kicks,
plants and sensors; the task's cost, not the training reward), seeded from
:data:`krang_env.seeds.VALIDATION`, which no evaluation, tuning or training seed overlaps; the
final evaluation uses :data:`krang_env.seeds.TRAINING_REPORT`.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecNormalize

from krang_env.envs.task import make_task_config
from krang_env.evaluation import evaluate
from krang_env.evaluation.scenarios import Scenario
from krang_env.learned import LearnedPolicy, Settings, on_reference
from krang_env.seeds import VALIDATION

#: How the best checkpoint is chosen, as ``eval.json`` records it.
CRITERION = "most episodes kept up, then the longest mean time alive, then the lowest mean cost"


def checkpoint_rank(point: dict[str, Any]) -> tuple[float, float, float]:
    """The key that orders validated checkpoints, the best the largest: the share of episodes
    kept up, then the mean time alive (s), then the lower mean cost.

    Time alive comes before cost because a fallen episode is charged only up to its fall: among
    checkpoints that keep equally few episodes up, the one that falls soonest costs least, and
    "then the lowest cost" alone would keep an untrained policy that falls at once over one that
    nearly balances. Where every episode is kept up the times alive are equal and cost decides.
    """
    return (point["success_rate"], point["time_alive_mean"], -point["cost_mean"])


def nominal_success(policy: Any, episodes: int, seed: int) -> Any:
    """The harness's result on ``episodes`` seeded nominal episodes of the task."""
    return evaluate(policy, ["nominal"], episodes=episodes, seed=seed).results[0]


def validation_scenario(env_id: str) -> Scenario:
    """The task of ``env_id`` as registered (its own draws of starts, kicks, plants and
    sensors; the task's cost, not the training reward), over its registered episode length:
    the conditions a checkpoint is validated under.

    The harness steps one control period at a time and a trained policy holds each decision
    for its own ``action_repeat`` periods, so the id's action repeat leaves the task: kept,
    every decision would be held ten times as long and the episode would last ten times its
    length."""
    from krang_env.envs.registration import VARIANTS, max_episode_steps

    task = dict(VARIANTS[env_id][0])
    repeat = int(task.pop("action_repeat", 1))
    period = make_task_config(**task).control_period * repeat
    return Scenario(
        f"validation on {env_id}",
        "4",
        f"{env_id} as registered, on the validation seeds",
        env_kwargs=task,
        duration=max_episode_steps(env_id) * period,
    )


class LearningCurve(BaseCallback):
    """Every ``every`` timesteps, the policy as it stands (deterministic, with the current
    observation statistics) on ``episodes`` validation episodes of the training task, seeded
    from :data:`krang_env.seeds.VALIDATION` (seeds no evaluation, tuning or training uses).
    Records success and cost per checkpoint, the timesteps and training wall time
    (validations excluded) at which a checkpoint first keeps every episode up, and keeps the
    best checkpoint by :func:`checkpoint_rank`."""

    def __init__(self, env_id: str, settings_of: Callable[[VecNormalize], Settings], every: int, episodes: int):
        """``settings_of`` gives the ``krang.json`` settings of the model as it stands, from its
        ``VecNormalize`` (so that a checkpoint is validated exactly as it would load)."""
        super().__init__()
        self.settings_of, self.every, self.episodes = settings_of, every, episodes
        self.scenario = validation_scenario(env_id)
        self.points: list[dict[str, Any]] = []
        self.best: Optional[dict[str, Any]] = None
        self._best_state: Optional[tuple[dict[str, Any], Any]] = None
        self._next = every
        self._eval_s = 0.0
        self._start = 0.0

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()
        # The untrained policy is the curve's first point: for a residual it is the reference
        # itself, so the curve shows whether training improved on it at all.
        self._validate()

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.every
            self._validate()
        return True

    def _validate(self) -> None:
        t0 = time.perf_counter()
        train_wall_s = t0 - self._start - self._eval_s
        env = self.model.get_vec_normalize_env()
        assert env is not None, "the trainer wraps every env in VecNormalize"
        settings = self.settings_of(env)
        policy = on_reference(LearnedPolicy(self.model, settings))
        r = evaluate(policy, [self.scenario], episodes=self.episodes, seed=VALIDATION.start).results[0]
        self._eval_s += time.perf_counter() - t0
        point = {
            "timesteps": int(self.num_timesteps),
            "train_wall_s": round(train_wall_s, 1),
            "success_rate": r.success_rate,
            "time_alive_mean": float(np.mean([e.time_alive for e in r.episodes])),
            "cost_mean": r.cost_mean,
        }
        self.points.append(point)
        if self.best is None or checkpoint_rank(point) > checkpoint_rank(self.best):
            self.best = point
            rms = None if env is None or not env.norm_obs else copy.deepcopy(env.obs_rms)
            self._best_state = (copy.deepcopy(self.model.policy.state_dict()), rms)
        print(
            f"validation at {point['timesteps']} steps ({train_wall_s:.0f} s): "
            f"{point['success_rate']:.0%} up, {point['time_alive_mean']:.2f} s alive, "
            f"mean cost {point['cost_mean']:.4f}",
            flush=True,
        )

    def restore_best(self) -> None:
        """Puts the best checkpoint's weights and observation statistics back into the model."""
        if self._best_state is None:
            return
        weights, rms = self._best_state
        self.model.policy.load_state_dict(weights)
        env = self.model.get_vec_normalize_env()
        if rms is not None and env is not None:
            env.obs_rms = rms

    def first_full_success(self) -> Optional[dict[str, Any]]:
        """The first checkpoint that kept every validation episode up, or ``None``."""
        return next((p for p in self.points if p["success_rate"] == 1.0), None)


def evaluate_saved(out: Path, episodes: int, seed: int) -> dict[str, Any]:
    """The saved policy (loaded as a user would) and LQR on the same seeded nominal episodes."""
    from krang_env.control.policies import LQRPolicy
    from krang_env.learned import load

    result: dict[str, Any] = {}
    for label, policy in (("policy", load(out)), ("LQR", LQRPolicy())):
        r = nominal_success(policy, episodes, seed)
        fell = [e for e in r.episodes if not e.success]
        result[label] = {
            "success_rate": r.success_rate,
            "falls": len(fell),
            "cost_mean": r.cost_mean,
            "mean_fall_time_s": float(np.mean([e.time_alive for e in fell])) if fell else None,
        }
    result.update(episodes=episodes, seeds=[seed, seed + episodes - 1], scenario="nominal")
    return result
