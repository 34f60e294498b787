"""A local Ray of 2 CPUs shared by the RLlib tests, shut down at the end of the session even
when a test fails (``tests/rllib/run`` adds ``ray stop --force`` for a killed run)."""

from __future__ import annotations

import pytest

#: CPUs of the test Ray: one per env runner of the training test.
NUM_CPUS = 2


@pytest.fixture(scope="session")
def local_ray():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=NUM_CPUS, include_dashboard=False, logging_level="ERROR", log_to_driver=False)
    try:
        yield ray
    finally:
        ray.shutdown()
