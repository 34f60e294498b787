"""A local Ray of 2 CPUs for the tests of a module, shut down at the end of the module even
when a test fails (``tests/rllib/run`` adds ``ray stop --force`` for a killed run). One module
at a time: the cluster of ``test_cluster.py`` must not find this one running."""

from __future__ import annotations

import pytest

#: CPUs of the test Ray: one per env runner of the training test.
NUM_CPUS = 2


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=NUM_CPUS, include_dashboard=False, logging_level="ERROR", log_to_driver=False)
    try:
        yield ray
    finally:
        ray.shutdown()
