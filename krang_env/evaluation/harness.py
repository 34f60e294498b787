"""The evaluation harness: runs a policy on scenarios in the native vector env and tallies
the metrics (the protocol and the metrics are described in :mod:`krang_env.evaluation`)."""

# Why one long file: evaluate() is one pipeline: scenarios to batched episodes, the policy loop,
# and the per-episode metrics, each step feeding the next.

from __future__ import annotations

import copy
import math
import os
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np
from numpy.typing import NDArray

from krang_env._core import TaskConfig, episode_cost
from krang_env.control.kalman import KalmanObservationFilter
from krang_env.control.policies import LQGPolicy, LQRPolicy
from krang_env.control.settling import settling_time
from krang_env.evaluation.results import EpisodeResult, EvaluationResults, ScenarioResult
from krang_env.evaluation.scenarios import SCENARIOS, Scenario, get
from krang_env.policy_loop import run_policy

__all__ = ["evaluate", "make_policy"]

#: A current within this of the limit counts as saturated, A.
_SATURATION_TOLERANCE = 1e-9

#: The band that "x has returned" means, m: :attr:`EpisodeResult.x_return_time` is the time
#: from which ``|x|`` stays within it.
X_RETURN_BAND = 0.1

#: The report's practical limit on wheel travel, m (section 4.7: "we don't want the distance
#: to be traveled beyond a maximum of 7 meters"): an episode kept up with ``max |x|`` within
#: it is a success under the travel limit too (:attr:`EpisodeResult.success_within_travel`).
TRAVEL_LIMIT = 7.0


def make_policy(
    spec: Union[str, os.PathLike],
    vecnormalize: Union[str, os.PathLike, bool, None] = None,
    action_bound: Union[float, str, None] = "auto",
    *,
    trust_pickle: bool = False,
) -> Any:
    """A policy from its name or path:

    * ``"lqr"`` -> :class:`~krang_env.control.policies.LQRPolicy`, ``"lqg"`` ->
      :class:`~krang_env.control.policies.LQGPolicy` (defaults);
    * a shipped learned balancer (``"ppo"``, ``"sac"``, ``"td3"``), a folder written by
      ``baselines/train_sb3.py`` or ``baselines/train_rllib.py``, or the ``model.zip`` or
      ``krang.json`` inside one -> :func:`krang_env.learned.load`, which applies the model's
      own scaling and decision period and reads no pickle;
    * with ``trust_pickle=True`` only: an RLlib checkpoint folder ->
      :func:`krang_env.integrations.rllib.load_checkpoint` (needs Ray and torch), and any other SB3 ``.zip``
      -> :func:`krang_env.integrations.sb3.load_sb3_policy` (with ``vecnormalize`` and ``action_bound``; a
      bare model says nothing of its decision period, so it decides every control period).
      Both unpickle the files, **which runs code from them: pass True only for files from a
      source you trust.**

    Raises:
        ValueError: a pickle without ``trust_pickle``.
    """
    from krang_env.learned import balancer_folder, load

    text = os.fspath(spec)
    if text.lower() == "lqr":
        return LQRPolicy()
    if text.lower() == "lqg":
        return LQGPolicy()
    folder = balancer_folder(spec)
    if folder is not None:
        return load(folder, trust_pickle=trust_pickle)
    checkpoint = (Path(text) / "rllib_checkpoint.json").is_file()
    if not trust_pickle:
        what = "an RLlib checkpoint" if checkpoint else "an SB3 model without krang.json"
        raise ValueError(
            f"{text}: {what} is loaded by unpickling it, which runs code from its files; "
            "pass trust_pickle=True (krang-env evaluate --trust-pickle) only for files from a source you trust"
        )
    if checkpoint:
        from krang_env.integrations.rllib import load_checkpoint

        return load_checkpoint(text)
    from krang_env.integrations.sb3.models import load_sb3_policy

    return load_sb3_policy(spec, vecnormalize=vecnormalize, action_bound=action_bound)


class _Tally:
    """Per-episode metrics over a batch. Each control period's samples go into a buffer of
    :attr:`CHUNK` periods, summarised in one vectorised pass when it fills (per-period numpy
    work on a handful of envs would cost more than the simulation). The settling time needs
    each episode's whole trajectory (its band is relative to the peak), so the true states are
    also kept: 32 bytes per env and period."""

    CHUNK = 512

    def __init__(self, initial_states: NDArray[np.float64], scenario: Scenario, config: TaskConfig):
        n = initial_states.shape[0]
        # The cost is the core's (the native rollout's), with the task's reward weights.
        self.config = config
        # The same cost with the x term out, so that controllers with and without an x loop
        # are costed on the same footing (the report's references run without one).
        weights_no_x = np.asarray(config.reward_state_weights, dtype=np.float64) * np.array([1.0, 1.0, 0.0, 1.0])
        self.config_no_x = TaskConfig(**{**config.to_dict(), "reward_state_weights": weights_no_x})
        self.dt = scenario.control_period
        self.half = scenario.duration / 2.0 - 1e-9 * self.dt
        self.limit = scenario.max_current
        phi0 = np.abs(initial_states[:, 0])
        self.initial_states = initial_states.copy()
        self.cost = np.zeros(n)
        self.cost_no_x = np.zeros(n)
        self.current_squared = np.zeros(n)
        self.max_x = np.abs(initial_states[:, 2])
        # The time of the last period that ended with |x| outside the band (0: never).
        self.last_out = np.zeros(n)
        # Chatter: sum and count of |u_k - u_{k-1}| over the periods alive.
        self.du_sum = np.zeros(n)
        self.du_count = np.zeros(n, dtype=np.int64)
        self.last_u = np.zeros(n)
        self.max_phi = phi0.copy()
        self.peak_u = np.zeros(n)
        self.saturated = np.zeros(n, dtype=np.int64)
        self.steps = np.zeros(n, dtype=np.int64)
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
        # Alive and with physics that did not diverge: the periods that cost (as in the core).
        self._costs = np.zeros((self.CHUNK, n), dtype=bool)
        self._fill = 0
        self._trajectory: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []

    def update(self, alive: NDArray[np.bool_], states: Any, currents: Any, t: Any, diverged: Any) -> None:
        """One period's samples: the state at its end, the current held over it, the time at
        its end, whether its physics diverged; ``alive``: the envs whose episode was still
        running during it."""
        k = self._fill
        self._states[k] = states
        self._currents[k] = currents
        self._times[k] = t
        self._alive[k] = alive
        self._costs[k] = alive & ~np.asarray(diverged, dtype=bool)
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
        u2 = u * u
        costs = self._costs[:k]
        self.cost = episode_cost(self.config, s, u, costs, self.cost)
        self.cost_no_x = episode_cost(self.config_no_x, s, u, costs, self.cost_no_x)
        self.current_squared += self.dt * np.where(mask, u2, 0.0).sum(axis=0)
        abs_x = np.abs(s[:, :, 2])
        self.max_x = np.maximum(self.max_x, np.where(mask, abs_x, 0.0).max(axis=0))
        self.last_out = np.maximum(self.last_out, np.where(mask & (abs_x > X_RETURN_BAND), t, 0.0).max(axis=0))
        # The first period of an episode has no predecessor; later ones follow the last
        # current of the previous chunk, or the one before them in this chunk.
        previous = np.vstack([self.last_u[None, :], u[:-1]])
        has_previous = mask & np.vstack([(self.steps > 0)[None, :], mask[:-1]])
        self.du_sum += np.where(has_previous, np.abs(u - previous), 0.0).sum(axis=0)
        self.du_count += has_previous.sum(axis=0)
        self.max_phi = np.maximum(self.max_phi, np.where(mask, phi, 0.0).max(axis=0))
        self.peak_u = np.maximum(self.peak_u, np.where(mask, abs_u, 0.0).max(axis=0))
        if self.limit is not None:
            self.saturated += (mask & (abs_u >= self.limit - _SATURATION_TOLERANCE)).sum(axis=0)
        alive_steps = mask.sum(axis=0)
        self.steps += alive_steps
        self._trajectory.append((s.copy(), t.copy()))
        # An env is alive over a prefix of the chunk: its last sample is at alive_steps - 1.
        some = alive_steps > 0
        cols = np.flatnonzero(some)
        last = alive_steps[some] - 1
        self.time_alive[cols] = t[last, cols]
        self.final_x[cols] = s[last, cols, 2]
        self.last_u[cols] = u[last, cols]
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
        states = np.concatenate([chunk for chunk, _ in self._trajectory])
        times = np.concatenate([chunk for _, chunk in self._trajectory])
        out = []
        for i, seed in enumerate(seeds):
            success = not self.fell[i]
            settling = math.nan
            if success:
                # The episode's samples: the initial state at t = 0, then its periods alive.
                alive = int(self.steps[i])
                settling = settling_time(
                    np.concatenate([[0.0], times[:alive, i]]),
                    np.vstack([self.initial_states[i], states[:alive, i]]),
                )
            wander = math.sqrt(self.m2[i] / self.count2[i]) if self.count2[i] > 0 else math.nan
            x_return = math.nan
            if success:
                # Still outside the band at the end: it never returned.
                x_return = math.inf if abs(self.final_x[i]) > X_RETURN_BAND else float(self.last_out[i])
            chatter = self.du_sum[i] / self.du_count[i] if self.du_count[i] else 0.0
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
                    cost_no_x=float(self.cost_no_x[i]),
                    current_squared=float(self.current_squared[i]),
                    chatter=float(chatter),
                    max_abs_x=float(self.max_x[i]),
                    x_return_time=x_return,
                    success_within_travel=bool(success and self.max_x[i] <= TRAVEL_LIMIT),
                )
            )
        return tuple(out)


def _policy_for(policy: Any, scenario: Scenario) -> tuple[Any, str]:
    if not scenario.policy_overrides:
        return _own_copy(policy), "none"
    with_overrides = getattr(policy, "with_overrides", None)
    if callable(with_overrides):
        return with_overrides(**scenario.policy_overrides), "applied"
    return policy, "not applicable"


def _own_copy(policy: Any) -> Any:
    """A policy that filters its observations keeps state across calls (its filters), so each
    scenario of each call runs a copy of its own: another thread's evaluation, or the
    previous scenario, cannot advance its filters, and the caller's policy is left as it was.
    A stateless policy is shared as it is.

    Raises:
        TypeError: a filtering policy that cannot be copied (it cannot be evaluated safely).
    """
    if not getattr(policy, "filters_observations", False):
        return policy
    try:
        return copy.deepcopy(policy)
    except Exception as exc:  # whatever the policy's own copying raises
        raise TypeError(
            f"policy {type(policy).__name__} filters its observations (it keeps state across calls) and cannot be "
            f"copied ({type(exc).__name__}: {exc}); evaluate runs a copy per scenario so that calls do not share it"
        ) from None


def _run_scenario(
    policy: Any, scenario: Scenario, episodes: int, seed: int, num_threads: Optional[int]
) -> ScenarioResult:
    start = time.perf_counter()
    actor, overrides = _policy_for(policy, scenario)
    own_filter = bool(getattr(actor, "filters_observations", False))
    kalman = None
    filter_label = None
    if scenario.observation_filter == "kalman":
        if own_filter:
            filter_label = "kalman (policy's own)"
        else:
            filter_label = "kalman"
            kalman = KalmanObservationFilter(scenario.control_period)
    env = scenario.make_env(episodes, num_threads=num_threads)
    first_seed = seed + scenario.seed
    obs, info = env.reset(seed=first_seed, options=scenario.episode_options(first_seed, episodes))
    tally = _Tally(np.asarray(info["state"], dtype=np.float64), scenario, env.task_config)

    def on_step(alive: NDArray[np.bool_], info: dict[str, Any]) -> None:
        tally.update(
            alive,
            np.asarray(info["state"]),
            np.asarray(info["current"]),
            np.asarray(info["time"]),
            np.asarray(info["diverged"]),
        )

    tally.fell = run_policy(actor, env, obs, scenario.max_episode_steps, observation_filter=kalman, on_step=on_step)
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
    ray: Union[bool, str, None] = None,
) -> EvaluationResults:
    """Run ``policy`` on each scenario (see :mod:`krang_env.evaluation` for the protocol and
    the metrics).

    Args:
        policy: an object with SB3's ``predict`` (batched, ``(N, 4) -> (N, 1)``), or a spec for
            :func:`make_policy` (``"lqr"``, ``"lqg"``, a shipped name or a trained balancer's
            folder; nothing that needs unpickling). A policy that filters its observations
            (``filters_observations``, e.g. :class:`~krang_env.control.policies.LQGPolicy`) runs as a
            copy per scenario, so that concurrent calls sharing it get the results each gets
            alone and the policy itself is left as it was.
        scenarios: scenario names or :class:`~krang_env.evaluation.scenarios.Scenario` objects (one or
            several); ``None``: every registered scenario.
        episodes: episodes per scenario (the envs of one batch), >= 1.
        seed: episode ``i`` of a scenario is seeded with ``seed + scenario.seed + i``. Results
            are deterministic for a fixed seed (and do not depend on ``num_threads``).
        num_threads: threads of the native env; ``None``: its default.
        progress: show a tqdm progress bar (a line per scenario on stderr without tqdm; a
            line per finished scenario on Ray).
        ray: ``None`` or ``False``: run here. ``True``: one Ray task per scenario on a local
            Ray; ``"auto"``, ``"HOST:PORT"`` or ``"ray://HOST:10001"``: on that cluster
            (:mod:`krang_env.evaluation.on_ray`; needs ``pip install "krang-env[rllib]"``).
            The episodes are identical to the local run's for the same seeds; only the wall
            times differ. All or nothing: a scenario lost with its node runs again on
            another, and one lost beyond Ray's retries raises
            :class:`~krang_env.integrations.ray_cluster.ClusterFailure`.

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
    if ray is not None and ray is not False:
        from krang_env.evaluation.on_ray import run_scenarios_on_ray

        results = run_scenarios_on_ray(
            _run_scenario, policy, todo, int(episodes), int(seed), num_threads, ray, progress
        )
    else:
        results = _run_here(policy, todo, int(episodes), int(seed), num_threads, progress)
    return EvaluationResults(
        policy=repr(policy),
        seed=int(seed),
        episodes=int(episodes),
        results=tuple(results),
        wall_s=time.perf_counter() - start,
    )


def _run_here(
    policy: Any, todo: Sequence[Scenario], episodes: int, seed: int, num_threads: Optional[int], progress: bool
) -> list[ScenarioResult]:
    """The scenarios one after the other in this process, with the progress bar."""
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
            result = _run_scenario(policy, scenario, episodes, seed, num_threads)
            results.append(result)
            if bar is not None:
                bar.update(1)
            elif progress:
                print(f"{scenario.name}: success {result.success_rate:.2f} ({result.wall_s:.2f} s)", file=sys.stderr)
    finally:
        if bar is not None:
            bar.close()
    return results
