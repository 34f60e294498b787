"""The scenarios of an evaluation as Ray tasks, one per scenario, on a local Ray or a cluster.

A task runs exactly the local code (:func:`krang_env.evaluation.harness._run_scenario`) on
the scenario's whole batch of seeds, so the episodes are bit for bit those of the local run:
the physics of an env does not depend on its batch, but a policy's batched float arithmetic
(BLAS picks its kernels by the batch's shape) could, so a scenario's seeds are not split
further. Every node of a cluster needs krang-env (and the policy's own dependencies)
installed in the same version.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any, Optional, Union

from krang_env.evaluation.results import ScenarioResult
from krang_env.evaluation.scenarios import Scenario
from krang_env.integrations.ray_cluster import ClusterFailure, _describe, ray_session

__all__ = ["TASK_RETRIES", "run_scenarios_on_ray"]

#: Times Ray runs a scenario's task again when its worker or its node dies (Ray's default for
#: tasks, stated here because the results rely on it): a scenario's episodes depend only on
#: its seeds, so a rerun elsewhere gives the same numbers.
TASK_RETRIES = 3


def run_scenarios_on_ray(
    run_scenario: Callable[..., ScenarioResult],
    policy: Any,
    scenarios: Sequence[Scenario],
    episodes: int,
    seed: int,
    num_threads: Optional[int],
    address: Union[bool, str],
    progress: bool = False,
) -> list[ScenarioResult]:
    """The result of each scenario, in the order given, each computed by a Ray task of one
    CPU running ``run_scenario`` (the harness's own, passed in so that this module does not
    import the harness). ``address``: ``True`` for a local Ray, else a cluster address (see
    :func:`krang_env.integrations.ray_cluster.ray_session`); the policy is shipped to the tasks once, by
    the object store.

    All or nothing: a task lost with its worker or node runs again on another (up to
    :data:`TASK_RETRIES` times), and a task lost beyond that abandons the evaluation.

    Raises:
        ClusterFailure: Ray lost a scenario's task beyond its retries (the message names the
            scenario); no result is returned.
    """

    with ray_session(address, feature="evaluating over Ray") as ray:
        run = ray.remote(num_cpus=1, max_retries=TASK_RETRIES)(run_scenario)
        policy_ref = ray.put(policy)
        order = [run.remote(policy_ref, s, episodes, seed, num_threads) for s in scenarios]
        names = {ref: s.name for ref, s in zip(order, scenarios)}
        # On a lost task the other tasks are left to the session: one started here ends with
        # the block, and Ray stops a job's tasks with its driver. (Cancelling them first
        # races with their replies in Ray, which then aborts the driver's process.)
        if progress:
            waiting = list(order)
            while waiting:
                done, waiting = ray.wait(waiting, num_returns=1)
                result = _result(ray, done[0], names[done[0]], address)
                print(f"{result.name}: success {result.success_rate:.2f} ({result.wall_s:.2f} s)", file=sys.stderr)
        return [_result(ray, ref, names[ref], address) for ref in order]


def _result(ray: Any, ref: Any, name: str, address: Union[bool, str]) -> ScenarioResult:
    """The result of one scenario's task, or :class:`ClusterFailure` where Ray lost the task.

    A task's own error (the policy's) is Ray's ``RayTaskError``, an instance of the error the
    local run raises, and passes unchanged."""
    try:
        result: ScenarioResult = ray.get(ref)
    except ray.exceptions.RayTaskError:
        raise
    except ray.exceptions.RayError as exc:
        # Ray's first sentence says what happened; the rest is advice on its own tools.
        reported = (str(exc).strip().splitlines() or [""])[0].split(". ")[0].rstrip(".")
        raise ClusterFailure(
            f"evaluating over {_describe(address)}: Ray lost the task of scenario {name!r} "
            f"({type(exc).__name__}: {reported}; a lost task runs again at most {TASK_RETRIES} times); "
            "the evaluation is abandoned, with no partial result"
        ) from None
    return result
