"""Evaluate any policy with SB3's ``predict()`` on the scenarios of :mod:`krang_env.scenarios`.

::

    from krang_env.evaluation import evaluate
    from krang_env.policies import LQRPolicy

    results = evaluate(LQRPolicy(), ["nominal", "impulse_9000N_saturated"], episodes=8)
    print(results.to_markdown())
    results.to_csv("lqr.csv")

A policy is anything with ``predict(observation, state=None, episode_start=None,
deterministic=True) -> (actions, state)`` taking a batch ``(N, 4)`` of observations and
returning ``(N, 1)`` currents (A): :class:`krang_env.policies.LQRPolicy`,
:class:`~krang_env.policies.LQGPolicy`, or a Stable-Baselines3 model. A model trained under
``VecNormalize`` sees normalised observations; wrap it so that it sees what it was trained on:

* ``load_sb3_policy("run/model.zip")`` loads the model and, when a ``vecnormalize.pkl`` lies
  beside it (or is named with ``vecnormalize=``), wraps it in :class:`NormalizedPolicy`; a
  model acting in ``[-1, 1]`` (``baselines/train_sb3.py``'s ``NormalizeActions``) gets its
  actions scaled to ±50 A (``action_bound=``);
* or by hand: ``NormalizedPolicy.from_vecnormalize(model, "run/vecnormalize.pkl",
  action_low=-50, action_high=50)``, or ``NormalizedPolicy(model, obs_mean, obs_var,
  clip_obs=10.0)`` with the running statistics.

How a scenario runs (:func:`evaluate`): the scenario's native vector env holds
``num_envs = episodes`` envs with autoreset disabled, reset with seeds
``seed + scenario.seed + i`` and the scenario's reset options; the policy (with the scenario's
``policy_overrides`` applied through ``policy.with_overrides(**overrides)`` where it has that
method) gets the whole batch each control period, with ``episode_start`` true on the first
call only, until every episode has ended (fallen, or reached the scenario's duration).

Metrics (per episode, then aggregated over the scenario's episodes), all from the *true*
state and the *applied* (saturated) current, sampled at the control instants
``t_k = k T_s`` (the state after each period, plus the initial state for the tilt metrics):

* ``success``: the episode reached the duration without terminating (``|phi| > phi_limit``).
  Aggregate: ``success_rate``, the share of successful episodes.
* ``cost``: ``sum_k T_s (s_k^T Q s_k + R u_k^2)`` over the periods alive (``Q = I``, ``R = 1``,
  ``s_k`` the state at the end of period ``k``, ``u_k`` the current held over it; the
  native :func:`krang_env._core.rollout` integrates the same sum). A fallen episode's cost
  stops at the fall. Aggregates: ``cost_mean`` and ``cost_worst`` (max).
* ``max_abs_phi``: max ``|phi|``, rad (the table also shows degrees). Aggregate: max.
* ``peak_current``: max applied ``|u|``, A. Aggregate: max.
* ``saturated_share``: share of the periods alive with ``|u| >= max_current - 1e-9``
  (0 without a limit). Aggregate: pooled over the episodes' periods.
* ``settling_time``: the last sample time at which ``|phi| > 0.5°``; from the next sample on
  ``|phi|`` stays within 0.5° to the end. 0 when ``|phi|`` never leaves the band (the initial
  state counts); ``inf`` when the final sample is still outside (never settled); ``nan`` for a
  fallen episode. Aggregate: the mean over the successful episodes (``inf`` if one of them
  never settled, ``nan`` if none succeeded).
* ``final_x``: ``x`` at the episode's last sample (the fall for a fallen one), m.
  Aggregate: mean (signed).
* ``x_wander_rms``: RMS of ``x`` about its mean over the samples with ``t >= duration / 2``
  while alive, m (``nan`` if the episode fell before). Aggregate: mean over the episodes that
  have it.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import pickle
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Optional, Sequence, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from krang_env._core import KalmanBank
from krang_env.scenarios import SCENARIOS, Scenario, get, names

__all__ = [
    "COLUMNS",
    "SETTLING_BAND",
    "EpisodeResult",
    "EvaluationResults",
    "NormalizedPolicy",
    "ScenarioResult",
    "cli",
    "evaluate",
    "load_sb3_policy",
    "make_policy",
]

#: The settling band on ``|phi|``, rad: 0.5°.
SETTLING_BAND = math.radians(0.5)

#: A current within this of the limit counts as saturated, A.
_SATURATION_TOLERANCE = 1e-9

#: The columns of :meth:`EvaluationResults.rows` and the CSV, in order.
COLUMNS = (
    "scenario",
    "section",
    "episodes",
    "duration_s",
    "success_rate",
    "cost_mean",
    "cost_worst",
    "max_abs_phi_rad",
    "max_abs_phi_deg",
    "peak_current_A",
    "saturated_share",
    "settling_time_s",
    "final_x_m",
    "x_wander_rms_m",
    "observation_filter",
    "policy_overrides",
    "wall_s",
)


# ----------------------------------------------------------------------------------------------
# Results
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class EpisodeResult:
    """The metrics of one episode (see the module docstring for their definitions)."""

    seed: int
    success: bool
    steps: int
    time_alive: float
    cost: float
    max_abs_phi: float
    peak_current: float
    saturated_steps: int
    settling_time: float
    final_x: float
    x_wander_rms: float


@dataclass(frozen=True)
class ScenarioResult:
    """One scenario's aggregated metrics and its episodes.

    ``policy_overrides`` says what became of the scenario's overrides: ``"none"`` (the
    scenario has none), ``"applied"``, or ``"not applicable"`` (the policy has no
    ``with_overrides``). ``observation_filter`` is ``None``, ``"kalman"`` (run by the
    harness) or ``"kalman (policy's own)"`` (the policy filters itself; not filtered twice).
    """

    scenario: Scenario
    policy_overrides: str
    observation_filter: Optional[str]
    episodes: tuple[EpisodeResult, ...]
    wall_s: float

    @property
    def name(self) -> str:
        return self.scenario.name

    @property
    def success_rate(self) -> float:
        return float(np.mean([e.success for e in self.episodes]))

    @property
    def cost_mean(self) -> float:
        return float(np.mean([e.cost for e in self.episodes]))

    @property
    def cost_worst(self) -> float:
        return float(np.max([e.cost for e in self.episodes]))

    @property
    def max_abs_phi(self) -> float:
        """rad."""
        return float(np.max([e.max_abs_phi for e in self.episodes]))

    @property
    def peak_current(self) -> float:
        """A."""
        return float(np.max([e.peak_current for e in self.episodes]))

    @property
    def saturated_share(self) -> float:
        steps = sum(e.steps for e in self.episodes)
        return sum(e.saturated_steps for e in self.episodes) / steps if steps else 0.0

    @property
    def settling_time(self) -> float:
        """s; the mean over successful episodes (``inf``: one never settled; ``nan``: none
        succeeded)."""
        times = [e.settling_time for e in self.episodes if e.success]
        return float(np.mean(times)) if times else math.nan

    @property
    def final_x(self) -> float:
        """m, mean over the episodes."""
        return float(np.mean([e.final_x for e in self.episodes]))

    @property
    def x_wander_rms(self) -> float:
        """m, mean over the episodes alive in the second half (``nan`` if none)."""
        values = [e.x_wander_rms for e in self.episodes if not math.isnan(e.x_wander_rms)]
        return float(np.mean(values)) if values else math.nan

    def row(self) -> dict[str, Any]:
        """The scenario as one row, keyed by :data:`COLUMNS`."""
        overrides = self.policy_overrides
        if self.scenario.policy_overrides:
            overrides = f"{overrides}: " + ", ".join(
                f"{k}=" + ("(model)" if k == "model_params" else repr(v))
                for k, v in self.scenario.policy_overrides.items()
            )
        return {
            "scenario": self.scenario.name,
            "section": self.scenario.section,
            "episodes": len(self.episodes),
            "duration_s": self.scenario.duration,
            "success_rate": self.success_rate,
            "cost_mean": self.cost_mean,
            "cost_worst": self.cost_worst,
            "max_abs_phi_rad": self.max_abs_phi,
            "max_abs_phi_deg": math.degrees(self.max_abs_phi),
            "peak_current_A": self.peak_current,
            "saturated_share": self.saturated_share,
            "settling_time_s": self.settling_time,
            "final_x_m": self.final_x,
            "x_wander_rms_m": self.x_wander_rms,
            "observation_filter": self.observation_filter or "",
            "policy_overrides": overrides,
            "wall_s": self.wall_s,
        }


def _fmt(value: float, spec: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    if isinstance(value, float) and math.isinf(value):
        return "never"
    return format(value, spec)


@dataclass(frozen=True)
class EvaluationResults:
    """The results of :func:`evaluate`: one :class:`ScenarioResult` per scenario, in order.

    Iterate over it, index it by position or scenario name, or export it with :meth:`rows`,
    :meth:`to_csv` and :meth:`to_markdown`.
    """

    policy: str
    seed: int
    episodes: int
    results: tuple[ScenarioResult, ...]
    wall_s: float

    def __iter__(self):
        return iter(self.results)

    def __len__(self) -> int:
        return len(self.results)

    def __getitem__(self, key: Union[int, str]) -> ScenarioResult:
        if isinstance(key, str):
            for result in self.results:
                if result.scenario.name == key:
                    return result
            raise KeyError(f"no result for scenario {key!r}")
        return self.results[key]

    def rows(self) -> list[dict[str, Any]]:
        """One dict per scenario, keyed by :data:`COLUMNS` (floats unrounded; ``nan`` and
        ``inf`` as defined in the module docstring)."""
        return [r.row() for r in self.results]

    def to_csv(self, path: Union[str, os.PathLike]) -> None:
        """Write :meth:`rows` as CSV with a header of :data:`COLUMNS` (floats in full
        precision)."""
        with open(path, "w", newline="", encoding="utf-8") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS)
            writer.writeheader()
            for row in self.rows():
                writer.writerow({k: repr(v) if isinstance(v, float) else v for k, v in row.items()})

    def to_markdown(self) -> str:
        """A markdown table, one row per scenario (max |phi| in rad and degrees; settling
        "never" for ``inf``, "—" where undefined; overrides ✗ where not applicable)."""
        header = (
            "| Scenario | Section | Success | Cost mean | Cost worst | Max \\|φ\\| rad (deg) | "
            "Peak \\|u\\| (A) | Saturated | Settling (s) | Final x (m) | x wander RMS (m) | Filter | Overrides |"
        )
        lines = [header, "|" + "---|" * 13]
        mark = {"none": "—", "applied": "applied", "not applicable": "✗ n/a"}
        for r in self.results:
            phi = r.max_abs_phi
            lines.append(
                "| "
                + " | ".join(
                    [
                        f"`{r.scenario.name}`",
                        r.scenario.section,
                        f"{r.success_rate:.2f}",
                        _fmt(r.cost_mean, ".4g"),
                        _fmt(r.cost_worst, ".4g"),
                        f"{phi:.3f} ({math.degrees(phi):.1f}°)",
                        _fmt(r.peak_current, ".1f"),
                        f"{100 * r.saturated_share:.1f} %",
                        _fmt(r.settling_time, ".2f"),
                        _fmt(r.final_x, ".3f"),
                        _fmt(r.x_wander_rms, ".3f"),
                        r.observation_filter or "—",
                        mark.get(r.policy_overrides, r.policy_overrides),
                    ]
                )
                + " |"
            )
        return "\n".join(lines)


# ----------------------------------------------------------------------------------------------
# SB3 models
# ----------------------------------------------------------------------------------------------


class NormalizedPolicy:
    """A model trained on transformed observations and/or actions, fed raw observations and
    returning currents in A.

    * Observations (with ``obs_mean``/``obs_var``, as ``VecNormalize.normalize_obs``):
      ``clip((obs - obs_mean) / sqrt(obs_var + epsilon), -clip_obs, clip_obs)``, float32.
    * Actions (with ``action_low``/``action_high``, as Gymnasium's ``RescaleAction`` and the
      ``NormalizeActions`` wrapper of ``baselines/train_sb3.py``): the model acts in
      ``[-1, 1]``; ``a`` is clipped to it and mapped to ``low + (a + 1) / 2 * (high - low)``.

    Args:
        model: anything with SB3's ``predict``.
        obs_mean, obs_var: the running observation statistics, (4,)
            (``vecnormalize.obs_rms.mean`` and ``.var``); ``None``: observations pass as they
            are.
        clip_obs: the clip on normalised observations (``VecNormalize``'s default 10).
        epsilon: as ``VecNormalize``'s (default 1e-8).
        action_low, action_high: the env's action bounds, A (e.g. -50, 50); ``None``: actions
            pass as they are.
    """

    def __init__(
        self,
        model: Any,
        obs_mean: Optional[ArrayLike] = None,
        obs_var: Optional[ArrayLike] = None,
        clip_obs: float = 10.0,
        epsilon: float = 1e-8,
        action_low: Optional[float] = None,
        action_high: Optional[float] = None,
    ):
        self.model = model
        if (obs_mean is None) != (obs_var is None):
            raise ValueError("obs_mean and obs_var go together")
        self.obs_mean = None if obs_mean is None else np.asarray(obs_mean, dtype=np.float64)
        self.obs_var = None if obs_var is None else np.asarray(obs_var, dtype=np.float64)
        if self.obs_mean is not None and (self.obs_mean.shape != (4,) or self.obs_var.shape != (4,)):
            raise ValueError(f"obs_mean and obs_var must have shape (4,), got {self.obs_mean.shape} and {self.obs_var.shape}")
        if (action_low is None) != (action_high is None):
            raise ValueError("action_low and action_high go together")
        if action_low is not None and not float(action_low) < float(action_high):
            raise ValueError(f"action_low must be < action_high, got {action_low} and {action_high}")
        self.action_low = None if action_low is None else float(action_low)
        self.action_high = None if action_high is None else float(action_high)
        self.clip_obs = float(clip_obs)
        self.epsilon = float(epsilon)

    @classmethod
    def from_vecnormalize(cls, model: Any, vecnormalize: Any, action_low: Optional[float] = None, action_high: Optional[float] = None) -> "NormalizedPolicy":
        """Wrap ``model`` with the observation statistics of a ``VecNormalize`` (the object,
        or the path of its pickle; none if it does not normalise observations) and optional
        action bounds."""
        if isinstance(vecnormalize, (str, os.PathLike)):
            with open(vecnormalize, "rb") as f:
                vecnormalize = pickle.load(f)
        if not getattr(vecnormalize, "norm_obs", True):
            return cls(model, action_low=action_low, action_high=action_high)
        rms = vecnormalize.obs_rms
        return cls(
            model,
            rms.mean,
            rms.var,
            clip_obs=vecnormalize.clip_obs,
            epsilon=vecnormalize.epsilon,
            action_low=action_low,
            action_high=action_high,
        )

    def normalize(self, observation: ArrayLike) -> NDArray[np.float32]:
        """The observation as the model sees it."""
        obs = np.asarray(observation, dtype=np.float64)
        if self.obs_mean is None:
            return obs.astype(np.float32)
        return np.clip((obs - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon), -self.clip_obs, self.clip_obs).astype(np.float32)

    def predict(self, observation: ArrayLike, state: Any = None, episode_start: Any = None, deterministic: bool = True):
        actions, state = self.model.predict(
            self.normalize(observation), state=state, episode_start=episode_start, deterministic=deterministic
        )
        if self.action_low is not None:
            a = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
            actions = (self.action_low + (a + 1.0) * 0.5 * (self.action_high - self.action_low)).astype(np.float32)
        return actions, state

    def __repr__(self) -> str:
        parts = [type(self.model).__name__]
        if self.obs_mean is not None:
            parts.append("normalized observations")
        if self.action_low is not None:
            parts.append(f"actions scaled to [{self.action_low:g}, {self.action_high:g}]")
        return f"NormalizedPolicy({', '.join(parts)})"


def _sb3_algorithm(path: Path, algo: Union[str, type, None]) -> type:
    import stable_baselines3 as sb3

    if isinstance(algo, type):
        return algo
    if algo is not None:
        try:
            return getattr(sb3, str(algo).upper())
        except AttributeError:
            raise ValueError(f"unknown SB3 algorithm {algo!r}") from None
    from stable_baselines3.common.save_util import load_from_zip_file

    data, _, _ = load_from_zip_file(path, load_data=True, device="cpu")
    policy_class = data.get("policy_class")
    module = getattr(policy_class, "__module__", "") or str(policy_class)
    for name in ("sac", "td3", "ddpg", "dqn", "ppo", "a2c"):
        if f".{name}." in module:
            return getattr(sb3, name.upper())
    # PPO and A2C share ActorCriticPolicy; only PPO saves a clip range.
    return sb3.PPO if "clip_range" in data else sb3.A2C


def _unit_box(space: Any) -> bool:
    low, high = getattr(space, "low", None), getattr(space, "high", None)
    return low is not None and high is not None and np.all(low == -1.0) and np.all(high == 1.0)


def load_sb3_policy(
    path: Union[str, os.PathLike],
    vecnormalize: Union[str, os.PathLike, bool, None] = None,
    algo: Union[str, type, None] = None,
    action_bound: Union[float, str, None] = "auto",
    device: str = "cpu",
) -> Any:
    """Load a Stable-Baselines3 model for :func:`evaluate`.

    Args:
        path: the model's ``.zip`` (the suffix may be left out).
        vecnormalize: the ``VecNormalize`` pickle of the training run; ``None``: use
            ``vecnormalize.pkl`` beside the model if it exists; ``False``: none.
        algo: the algorithm (``"PPO"``, ``"SAC"``, a class, ...); ``None``: inferred from the
            saved policy class (SAC, TD3, DDPG, DQN; PPO vs A2C by the saved clip range).
        action_bound: the current, A, that an action of 1 stands for, for a model that acts in
            ``[-1, 1]`` (as ``baselines/train_sb3.py`` trains them): actions are scaled to
            ``±action_bound``. ``"auto"``: 50 A (the default task's Box) when the model's
            action space is ``Box(-1, 1)``, else no scaling; ``None``: no scaling.
        device: torch device.

    Returns:
        The model, or a :class:`NormalizedPolicy` around it when observations are normalised
        or actions scaled.
    """
    from krang_env._core import DEFAULT_MAX_CURRENT

    path = Path(path)
    if not path.exists() and path.suffix != ".zip" and path.with_suffix(".zip").exists():
        path = path.with_suffix(".zip")
    if not path.exists():
        raise FileNotFoundError(f"no SB3 model at {path}")
    model = _sb3_algorithm(path, algo).load(path, device=device)
    if action_bound == "auto":
        action_bound = DEFAULT_MAX_CURRENT if _unit_box(model.action_space) else None
    elif action_bound is not None:
        action_bound = float(action_bound)
        if not (math.isfinite(action_bound) and action_bound > 0):
            raise ValueError(f"action_bound must be > 0 A, 'auto' or None, got {action_bound!r}")
    bounds = {} if action_bound is None else {"action_low": -action_bound, "action_high": action_bound}
    if vecnormalize is None:
        beside = path.parent / "vecnormalize.pkl"
        vecnormalize = beside if beside.exists() else False
    if vecnormalize is not False:
        return NormalizedPolicy.from_vecnormalize(model, vecnormalize, **bounds)
    return NormalizedPolicy(model, **bounds) if bounds else model


def make_policy(
    spec: Union[str, os.PathLike],
    vecnormalize: Union[str, os.PathLike, bool, None] = None,
    action_bound: Union[float, str, None] = "auto",
) -> Any:
    """``"lqr"`` -> :class:`~krang_env.policies.LQRPolicy`, ``"lqg"`` ->
    :class:`~krang_env.policies.LQGPolicy` (defaults), anything else -> :func:`load_sb3_policy`
    (with ``vecnormalize`` and ``action_bound``)."""
    from krang_env.policies import LQGPolicy, LQRPolicy

    if str(spec).lower() == "lqr":
        return LQRPolicy()
    if str(spec).lower() == "lqg":
        return LQGPolicy()
    return load_sb3_policy(spec, vecnormalize=vecnormalize, action_bound=action_bound)


# ----------------------------------------------------------------------------------------------
# The harness
# ----------------------------------------------------------------------------------------------


class _Tally:
    """Per-episode metrics over a batch. Each control period's samples go into a buffer of
    :attr:`CHUNK` periods, summarised in one vectorised pass when it fills (per-period numpy
    work on a handful of envs would cost more than the simulation)."""

    CHUNK = 512

    def __init__(self, initial_states: NDArray[np.float64], scenario: Scenario):
        n = initial_states.shape[0]
        self.dt = scenario.control_period
        self.half = scenario.duration / 2.0 - 1e-9 * self.dt
        self.limit = scenario.max_current
        phi0 = np.abs(initial_states[:, 0])
        self.cost = np.zeros(n)
        self.max_phi = phi0.copy()
        self.peak_u = np.zeros(n)
        self.saturated = np.zeros(n, dtype=np.int64)
        self.steps = np.zeros(n, dtype=np.int64)
        self.last_outside = np.where(phi0 > SETTLING_BAND, 0.0, -math.inf)
        self.final_phi = phi0.copy()
        self.final_x = initial_states[:, 2].copy()
        self.time_alive = np.zeros(n)
        self.fell = np.zeros(n, dtype=bool)
        # x over the second half: count, mean and sum of squared deviations (Chan et al.).
        self.count2 = np.zeros(n)
        self.mean2 = np.zeros(n)
        self.m2 = np.zeros(n)
        self._states = np.zeros((self.CHUNK, n, 4))
        self._currents = np.zeros((self.CHUNK, n))
        self._times = np.zeros((self.CHUNK, n))
        self._alive = np.zeros((self.CHUNK, n), dtype=bool)
        self._fill = 0

    def update(self, alive: NDArray[np.bool_], states: Any, currents: Any, t: Any) -> None:
        """One period's samples: the state at its end, the current held over it, the time at
        its end; ``alive``: the envs whose episode was still running during it."""
        k = self._fill
        self._states[k] = states
        self._currents[k] = currents
        self._times[k] = t
        self._alive[k] = alive
        self._fill = k + 1
        if self._fill == self.CHUNK:
            self.flush()

    def flush(self) -> None:
        k = self._fill
        if k == 0:
            return
        self._fill = 0
        mask = self._alive[:k]
        s, u, t = self._states[:k], self._currents[:k], self._times[:k]
        phi = np.abs(s[:, :, 0])
        abs_u = np.abs(u)
        self.cost += self.dt * np.where(mask, np.einsum("kij,kij->ki", s, s) + u * u, 0.0).sum(axis=0)
        self.max_phi = np.maximum(self.max_phi, np.where(mask, phi, 0.0).max(axis=0))
        self.peak_u = np.maximum(self.peak_u, np.where(mask, abs_u, 0.0).max(axis=0))
        if self.limit is not None:
            self.saturated += (mask & (abs_u >= self.limit - _SATURATION_TOLERANCE)).sum(axis=0)
        alive_steps = mask.sum(axis=0)
        self.steps += alive_steps
        outside = np.where(mask & (phi > SETTLING_BAND), t, -math.inf).max(axis=0)
        self.last_outside = np.maximum(self.last_outside, outside)
        # An env is alive over a prefix of the chunk: its last sample is at alive_steps - 1.
        some = alive_steps > 0
        cols = np.flatnonzero(some)
        last = alive_steps[some] - 1
        self.time_alive[cols] = t[last, cols]
        self.final_phi[cols] = phi[last, cols]
        self.final_x[cols] = s[last, cols, 2]
        late = mask & (t >= self.half)
        count = late.sum(axis=0).astype(np.float64)
        if count.any():
            x = s[:, :, 2]
            safe = np.maximum(count, 1.0)
            mean = np.where(late, x, 0.0).sum(axis=0) / safe
            m2 = np.where(late, (x - mean) ** 2, 0.0).sum(axis=0)
            total = self.count2 + count
            delta = mean - self.mean2
            with np.errstate(invalid="ignore", divide="ignore"):
                self.m2 = np.where(
                    count > 0, self.m2 + m2 + delta**2 * self.count2 * count / np.maximum(total, 1.0), self.m2
                )
                self.mean2 = np.where(count > 0, self.mean2 + delta * count / np.maximum(total, 1.0), self.mean2)
            self.count2 = total

    def episodes(self, seeds: Sequence[int]) -> tuple[EpisodeResult, ...]:
        self.flush()
        out = []
        for i, seed in enumerate(seeds):
            success = not self.fell[i]
            if not success:
                settling = math.nan
            elif self.final_phi[i] > SETTLING_BAND:
                settling = math.inf
            else:
                settling = max(float(self.last_outside[i]), 0.0)
            wander = math.sqrt(self.m2[i] / self.count2[i]) if self.count2[i] > 0 else math.nan
            out.append(
                EpisodeResult(
                    seed=int(seed),
                    success=bool(success),
                    steps=int(self.steps[i]),
                    time_alive=float(self.time_alive[i]),
                    cost=float(self.cost[i]),
                    max_abs_phi=float(self.max_phi[i]),
                    peak_current=float(self.peak_u[i]),
                    saturated_steps=int(self.saturated[i]),
                    settling_time=settling,
                    final_x=float(self.final_x[i]),
                    x_wander_rms=wander,
                )
            )
        return tuple(out)


def _actions(actions: Any, n: int) -> NDArray[np.float64]:
    a = np.asarray(actions, dtype=np.float64)
    if a.size != n:
        raise ValueError(f"policy.predict returned actions of shape {a.shape} for {n} observations; expected ({n}, 1)")
    a = a.reshape(n, 1)
    if not np.all(np.isfinite(a)):
        raise ValueError("policy.predict returned non-finite actions")
    return a


def _policy_for(policy: Any, scenario: Scenario) -> tuple[Any, str]:
    if not scenario.policy_overrides:
        return policy, "none"
    with_overrides = getattr(policy, "with_overrides", None)
    if callable(with_overrides):
        return with_overrides(**scenario.policy_overrides), "applied"
    return policy, "not applicable"


def _run_scenario(policy: Any, scenario: Scenario, episodes: int, seed: int, num_threads: Optional[int]) -> ScenarioResult:
    start = time.perf_counter()
    actor, overrides = _policy_for(policy, scenario)
    own_filter = bool(getattr(actor, "filters_observations", False))
    bank = None
    filter_label = None
    if scenario.observation_filter == "kalman":
        if own_filter:
            filter_label = "kalman (policy's own)"
        else:
            filter_label = "kalman"
            bank = KalmanBank(episodes, scenario.control_period)
    env = scenario.make_env(episodes, num_threads=num_threads)
    first_seed = seed + scenario.seed
    obs, info = env.reset(seed=first_seed, options=dict(scenario.reset_options) or None)
    tally = _Tally(np.asarray(info["state"], dtype=np.float64), scenario)
    alive = np.ones(episodes, dtype=bool)
    episode_start = np.ones(episodes, dtype=bool)
    state = None
    for _ in range(scenario.max_episode_steps):
        seen = np.array(obs, dtype=np.float32)
        seen[~alive] = 0.0  # ended envs keep stepping; keep their drift away from the policy
        if bank is not None:
            estimates = bank.track(seen[:, :2].astype(np.float64), episode_start.tolist())
            seen[:, :2] = estimates
        actions, state = actor.predict(seen, state=state, episode_start=episode_start, deterministic=True)
        obs, _, terminated, truncated, info = env.step(_actions(actions, episodes))
        tally.update(alive, np.asarray(info["state"]), np.asarray(info["current"]), np.asarray(info["time"]))
        tally.fell |= terminated & alive
        alive &= ~(terminated | truncated)
        episode_start = np.zeros(episodes, dtype=bool)
        if not alive.any():
            break
    env.close()
    return ScenarioResult(
        scenario=scenario,
        policy_overrides=overrides,
        observation_filter=filter_label,
        episodes=tally.episodes(range(first_seed, first_seed + episodes)),
        wall_s=time.perf_counter() - start,
    )


def _scenario_list(scenarios: Union[None, str, Scenario, Iterable[Union[str, Scenario]]]) -> list[Scenario]:
    if scenarios is None:
        return list(SCENARIOS.values())
    if isinstance(scenarios, (str, Scenario)):
        scenarios = [scenarios]
    out = []
    for s in scenarios:
        if isinstance(s, Scenario):
            out.append(s)
        elif isinstance(s, str):
            out.append(get(s))
        else:
            raise TypeError(f"scenarios must hold names or Scenario objects, got {type(s).__name__}")
    if not out:
        raise ValueError("scenarios is empty")
    return out


def evaluate(
    policy: Any,
    scenarios: Union[None, str, Scenario, Iterable[Union[str, Scenario]]] = None,
    episodes: int = 8,
    seed: int = 0,
    num_threads: Optional[int] = None,
    progress: bool = False,
) -> EvaluationResults:
    """Run ``policy`` on each scenario (see the module docstring for the protocol and the
    metrics).

    Args:
        policy: an object with SB3's ``predict`` (batched, ``(N, 4) -> (N, 1)``), or a spec for
            :func:`make_policy` (``"lqr"``, ``"lqg"``, the path of an SB3 ``.zip``).
        scenarios: scenario names or :class:`~krang_env.scenarios.Scenario` objects (one or
            several); ``None``: every registered scenario.
        episodes: episodes per scenario (the envs of one batch), >= 1.
        seed: episode ``i`` of a scenario is seeded with ``seed + scenario.seed + i``. Results
            are deterministic for a fixed seed (and do not depend on ``num_threads``).
        num_threads: threads of the native env; ``None``: its default.
        progress: show a tqdm progress bar (a line per scenario on stderr without tqdm).

    Returns:
        :class:`EvaluationResults`.
    """
    if isinstance(policy, (str, os.PathLike)):
        policy = make_policy(policy)
    if not callable(getattr(policy, "predict", None)):
        raise TypeError(f"policy must have a predict() method, got {type(policy).__name__}")
    if not isinstance(episodes, (int, np.integer)) or isinstance(episodes, bool) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    todo = _scenario_list(scenarios)
    start = time.perf_counter()
    bar = None
    if progress:
        try:
            from tqdm.auto import tqdm

            bar = tqdm(total=len(todo), desc="evaluate", unit="scenario")
        except ImportError:
            bar = None
    results = []
    try:
        for scenario in todo:
            if bar is not None:
                bar.set_postfix_str(scenario.name)
            result = _run_scenario(policy, scenario, int(episodes), int(seed), num_threads)
            results.append(result)
            if bar is not None:
                bar.update(1)
            elif progress:
                print(f"{scenario.name}: success {result.success_rate:.2f} ({result.wall_s:.2f} s)", file=sys.stderr)
    finally:
        if bar is not None:
            bar.close()
    return EvaluationResults(
        policy=repr(policy),
        seed=int(seed),
        episodes=int(episodes),
        results=tuple(results),
        wall_s=time.perf_counter() - start,
    )


# ----------------------------------------------------------------------------------------------
# Command line
# ----------------------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="krang-env evaluate",
        description="Evaluate a policy on the report's section-4 scenarios and print a markdown table.",
    )
    parser.add_argument("--policy", default="lqr", help="lqr, lqg, or the path of an SB3 model .zip (default: lqr)")
    parser.add_argument(
        "--vecnormalize",
        default=None,
        help="VecNormalize pickle of an SB3 model (default: vecnormalize.pkl beside the .zip, if any)",
    )
    parser.add_argument(
        "--action-bound",
        type=float,
        default=None,
        metavar="A",
        help="current an action of 1 stands for, for SB3 models acting in [-1, 1] "
        "(default: 50 A when the model's action space is Box(-1, 1))",
    )
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--scenarios", nargs="+", metavar="NAME", help="scenario names (default: all)")
    which.add_argument("--group", metavar="SECTION", help="the scenarios of a section, e.g. 4.2 or 4.8")
    parser.add_argument("--episodes", type=int, default=8, help="episodes per scenario (default: 8)")
    parser.add_argument("--seed", type=int, default=0, help="first seed (default: 0)")
    parser.add_argument("--num-threads", type=int, default=None, help="native threads (default: automatic)")
    parser.add_argument("--csv", metavar="PATH", help="also write the results as CSV")
    parser.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="show a progress bar (default: on a terminal, for more than a few scenarios)",
    )
    parser.add_argument("--list", action="store_true", help="list the scenarios and exit")
    return parser


def cli(argv: Optional[Sequence[str]] = None) -> int:
    """``krang-env evaluate --policy lqr|lqg|PATH.zip [--scenarios NAME ...|--group 4.2]
    [--episodes 8] [--seed 0] [--csv out.csv]``: prints the markdown table; returns the exit
    status (0, or 2 for a bad argument). ``argv`` excludes the program name; a leading
    ``"evaluate"`` is skipped."""
    args_in = list(sys.argv[1:] if argv is None else argv)
    if args_in[:1] == ["evaluate"]:
        args_in = args_in[1:]
    parser = _parser()
    args = parser.parse_args(args_in)
    if args.list:
        from krang_env.scenarios import markdown_table

        print(markdown_table())
        return 0
    try:
        selected = names(args.group) if args.group else (args.scenarios or None)
        bound = "auto" if args.action_bound is None else args.action_bound
        policy = make_policy(args.policy, vecnormalize=args.vecnormalize, action_bound=bound)
        # Long runs show their progress on a terminal unless asked not to.
        progress = args.progress if args.progress is not None else (sys.stderr.isatty() and len(selected if selected is not None else SCENARIOS) > 4)
        results = evaluate(policy, selected, episodes=args.episodes, seed=args.seed, num_threads=args.num_threads, progress=progress)
    except (KeyError, ValueError, TypeError, FileNotFoundError) as err:
        message = err.args[0] if isinstance(err, KeyError) and err.args else err
        print(f"krang-env evaluate: error: {message}", file=sys.stderr)
        return 2
    print(results.to_markdown())
    print(f"\n{len(results)} scenarios x {results.episodes} episodes, seed {results.seed}, {results.wall_s:.1f} s")
    if args.csv:
        results.to_csv(args.csv)
    return 0


if __name__ == "__main__":
    sys.exit(cli())
