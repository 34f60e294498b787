"""Evaluate any policy with SB3's ``predict()`` on the scenarios of :mod:`krang_env.evaluation.scenarios`.

::

    from krang_env.evaluation import evaluate
    from krang_env.control.policies import LQRPolicy

    results = evaluate(LQRPolicy(), ["nominal", "impulse_9000N_saturated"], episodes=8)
    print(results.to_markdown())
    results.to_csv("lqr.csv")

A policy is anything with ``predict(observation, state=None, episode_start=None,
deterministic=True) -> (actions, state)`` taking a batch ``(N, 4)`` of observations and
returning ``(N, 1)`` currents (A): :class:`krang_env.control.policies.LQRPolicy`,
:class:`~krang_env.control.policies.LQGPolicy`, or a Stable-Baselines3 model. A model trained under
``VecNormalize`` sees normalised observations; wrap it so that it sees what it was trained on:

* ``krang_env.integrations.sb3.load_sb3_policy("run/model.zip")`` loads the model and, when a ``vecnormalize.pkl`` lies
  beside it (or is named with ``vecnormalize=``), wraps it in :class:`NormalizedPolicy`; a
  model acting in ``[-1, 1]`` (``baselines/train_sb3.py``'s ``NormalizeActions``) gets its
  actions scaled to ±50 A (``action_bound=``);
* or by hand: ``NormalizedPolicy.from_vecnormalize(model, "run/vecnormalize.pkl",
  action_low=-50, action_high=50)``, or ``NormalizedPolicy(model, obs_mean, obs_var,
  clip_obs=10.0)`` with the running statistics.

How a scenario runs (:func:`evaluate`): the scenario's native vector env holds
``num_envs = episodes`` envs with autoreset disabled, reset with seeds
``seed + scenario.seed + i`` and the scenario's per-episode options
(:meth:`~krang_env.evaluation.scenarios.Scenario.episode_options`: the study's values, with the nuisance
variables drawn per episode under its seed); the policy (with the scenario's
``policy_overrides`` applied through ``policy.with_overrides(**overrides)`` where it has that
method) gets the whole batch each control period, with ``episode_start`` true on the first
call only, until every episode has ended (fallen, or reached the scenario's duration).

Metrics (per episode, then aggregated over the scenario's episodes), all from the *true*
state and the *applied* (saturated) current, sampled at the control instants
``t_k = k T_s`` (the state after each period, plus the initial state for the tilt metrics):

* ``success``: the episode reached the duration without terminating (``|phi| > phi_limit``).
  Aggregate: ``success_rate``, the share of successful episodes.
* ``cost``: ``sum_k T_s (s_k^T Q s_k + R u_k^2)`` over the periods alive, with the weights of
  the scenario's task (``Q = diag(reward_state_weights)``, ``R = reward_current_weight``; by
  default ``I`` and 1, the LQR weights of section 4.2), ``s_k`` the state at the end of period
  ``k``, ``u_k`` the current held over it, a period whose physics diverged adding nothing.
  The core adds it up (:func:`krang_env._core.episode_cost`), in the order the native
  :func:`krang_env._core.rollout` adds its cost, so the two agree bit for bit on the same
  trajectory. A fallen episode's cost stops at the fall. Aggregates: ``cost_mean`` and
  ``cost_worst`` (max).
* ``max_abs_phi``: max ``|phi|``, rad (the table also shows degrees). Aggregate: max.
* ``peak_current``: max applied ``|u|``, A. Aggregate: max.
* ``saturated_share``: share of the periods alive with ``|u| >= max_current - 1e-9``
  (0 without a limit). Aggregate: pooled over the episodes' periods.
* ``settling_time``: :func:`krang_env.control.settling.settling_time` of the episode's true states
  from ``t = 0`` (the initial state counts): the time from which phi, phidot and xdot stay
  within 2 % of their own peaks to the end; 0 when they never leave the band; ``inf`` when
  one is still outside at the final sample (not settled within the episode: the 2 % settling
  of a kicked LQR balancer without position control takes about 13 s); ``nan`` for a fallen
  episode. Aggregate: the mean over the successful episodes (``inf`` if one of them never
  settled, ``nan`` if none succeeded).
* ``final_x``: ``x`` at the episode's last sample (the fall for a fallen one), m.
  Aggregate: mean (signed).
* ``x_wander_rms``: RMS of ``x`` about its mean over the samples with ``t >= duration / 2``
  while alive, m (``nan`` if the episode fell before). Aggregate: mean over the episodes that
  have it.
* ``cost_no_x``: ``cost`` with the x term out (``Q = diag(q_phi, q_phidot, 0, q_xdot)``), so
  that a controller without an x loop (the report's references) and one with it are costed
  alike. Aggregate: mean.
* ``current_squared``: ``sum_k T_s u_k^2``, A² s (the effort). Aggregate: mean.
* ``chatter``: the mean of ``|u_k - u_{k-1}|`` over the episode's periods, A. Aggregate: mean.
* ``max_abs_x``: max ``|x|``, m. Aggregate: max.
* ``x_return_time``: the time from which ``|x|`` stays within 0.1 m to the end, s (0 when it
  never leaves; ``inf`` when outside at the end; ``nan`` for a fallen episode).
* ``success_within_travel``: kept up with ``max_abs_x`` within the report's 7 m travel limit
  (section 4.7). Aggregate: ``success_within_travel_rate``.

The package's modules: :mod:`~krang_env.evaluation.results` (the result types and their
writers), :mod:`~krang_env.evaluation.harness` (:func:`evaluate`) and
:mod:`~krang_env.evaluation.cli` (``krang-env evaluate``). The SB3 model loaders live beside
the SB3 adapter, in :mod:`krang_env.integrations.sb3.models`; they are re-exported here on first use, so
that importing this package never imports Stable-Baselines3 or torch.
"""

from __future__ import annotations

from typing import Any

from krang_env.evaluation.cli import cli
from krang_env.evaluation.harness import evaluate, make_policy
from krang_env.evaluation.results import COLUMNS, EpisodeResult, EvaluationResults, ScenarioResult

__all__ = [
    "COLUMNS",
    "EpisodeResult",
    "EvaluationResults",
    "NormalizedPolicy",
    "ScenarioResult",
    "cli",
    "evaluate",
    "load_sb3_policy",
    "make_policy",
]

#: Names served from :mod:`krang_env.integrations.sb3.models`, imported only when asked for.
_SB3_MODEL_NAMES = ("NormalizedPolicy", "load_sb3_policy")


def __getattr__(name: str) -> Any:
    if name in _SB3_MODEL_NAMES:
        from krang_env.integrations.sb3 import models

        return getattr(models, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
