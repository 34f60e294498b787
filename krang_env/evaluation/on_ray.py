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
from collections.abc import Sequence
from typing import Any, Optional, Union

from krang_env.evaluation.results import ScenarioResult
from krang_env.ray_cluster import ray_session
from krang_env.scenarios import Scenario

__all__ = ["run_scenarios_on_ray"]


def run_scenarios_on_ray(
    policy: Any,
    scenarios: Sequence[Scenario],
    episodes: int,
    seed: int,
    num_threads: Optional[int],
    address: Union[bool, str],
    progress: bool = False,
) -> list[ScenarioResult]:
    """The result of each scenario, in the order given, each computed by a Ray task of one
    CPU. ``address``: ``True`` for a local Ray, else a cluster address (see
    :func:`krang_env.ray_cluster.ray_session`); the policy is shipped to the tasks once, by
    the object store."""
    from krang_env.evaluation.harness import _run_scenario

    with ray_session(address, feature="evaluating over Ray") as ray:
        run = ray.remote(num_cpus=1)(_run_scenario)
        policy_ref = ray.put(policy)
        order = [run.remote(policy_ref, s, episodes, seed, num_threads) for s in scenarios]
        if progress:
            waiting = list(order)
            while waiting:
                done, waiting = ray.wait(waiting, num_returns=1)
                result = ray.get(done[0])
                print(f"{result.name}: success {result.success_rate:.2f} ({result.wall_s:.2f} s)", file=sys.stderr)
        return list(ray.get(order))
