"""A Ray cluster of two nodes on this machine (Ray's own ``ray.cluster_utils.Cluster``: each
node its own raylet and ports, the driver joining by the head's address): PPO with env runners
on both nodes, ``evaluate`` over the cluster equal to the local run, and a third node killed
during an evaluation, which gives the local numbers (Ray runs the lost task again) or one
``ClusterFailure``, never a part of the result. Run by ``tests/rllib/run``; skipped where Ray
is not installed."""

from __future__ import annotations

import io
import os
import re
import threading
from collections.abc import Iterator
from contextlib import contextmanager, redirect_stderr
from dataclasses import astuple
from pathlib import Path
from typing import Any, NamedTuple, Optional

import numpy as np
import pytest

ray = pytest.importorskip("ray")
pytest.importorskip("ray.rllib")

from ray._private import ray_constants  # noqa: E402
from ray.cluster_utils import Cluster  # noqa: E402

from krang_env.arguments import USER_ERRORS, user_error  # noqa: E402
from krang_env.control.policies import LQRPolicy  # noqa: E402
from krang_env.evaluation import evaluate, on_ray  # noqa: E402
from krang_env.evaluation.harness import _run_scenario  # noqa: E402
from krang_env.integrations.ray_cluster import ClusterFailure, ray_session  # noqa: E402
from krang_env.integrations.rllib import algorithm_config, env_classes  # noqa: E402

#: The nodes by the custom resource each declares: the head, the worker node of the module,
#: and the node a kill test adds and kills. One CPU each, so that two env runners of one CPU
#: fill the head and the worker and Ray has to place one on each.
HEAD, WORKER, DOOMED = "node_a", "node_b", "node_c"
ENV_RUNNERS = 2
ENVS_PER_RUNNER = 8
ITERATIONS = 2
BATCH = 256

#: LQR keeps every episode up, so each scenario's task runs its whole 10 s of simulated time
#: (about a second here): long enough for the watcher to see it and a kill to land in it.
SCENARIOS = ("nominal", "impulse_2000N", "tilt_10deg", "model_body_mass_140pct")
EPISODES = 3
SEED = 5

#: The head's checks of the other nodes: a killed node is known dead after about 1.5 s rather
#: than Ray's 15 s, and only then does Ray run its lost task again elsewhere. A node that
#: answers slowly still answers within the check's timeout (Ray's 10 s, kept).
HEALTH_CHECKS = {"health_check_period_ms": 500, "health_check_failure_threshold": 3}

#: A Ray worker titles its process ``ray::<function>`` while it runs a task (``ray::IDLE``
#: between tasks), and its parent is the raylet of its node.
TASK_TITLE = f"ray::{_run_scenario.__name__}".encode()
POLL_S = 0.02


class Nodes(NamedTuple):
    cluster: Any
    head: Any
    worker: Any


@pytest.fixture(scope="module")
def nodes() -> Iterator[Nodes]:
    """A head and a worker node, shut down at the end of the module also when a test fails.
    Without token authentication: in token mode the cluster would write a token into the
    user's home."""
    if ray.is_initialized():
        pytest.fail("a Ray is already running in this process; the cluster needs the driver to itself")
    cluster = Cluster(
        initialize_head=True,
        head_node_args={
            "num_cpus": 1,
            "resources": {HEAD: 1},
            "include_dashboard": False,
            "_system_config": HEALTH_CHECKS,
        },
        enable_token_auth=False,
    )
    try:
        worker = cluster.add_node(num_cpus=1, resources={WORKER: 1})
        cluster.wait_for_nodes()
        yield Nodes(cluster, cluster.head_node, worker)
    finally:
        ray.shutdown()
        cluster.shutdown()


@pytest.fixture(scope="module")
def trained(nodes):
    """PPO trained for two small iterations over the cluster, joined by its address as
    ``train_rllib.py --address`` joins one: (the node of each env runner, by its resource; the
    env class each runner holds; env steps sampled)."""
    with ray_session(nodes.cluster.address, feature="training with RLlib") as session:
        names = {node["NodeID"]: _name(node["Resources"]) for node in session.nodes() if node["Alive"]}
        config = algorithm_config(
            "ppo", "KrangBalance-v0", num_env_runners=ENV_RUNNERS, num_envs_per_env_runner=ENVS_PER_RUNNER, seed=0
        )
        config.training(train_batch_size_per_learner=BATCH, minibatch_size=128, num_epochs=1)
        algo = config.build_algo()
        try:
            where = algo.env_runner_group.foreach_env_runner(
                lambda runner: ray.get_runtime_context().get_node_id(), local_env_runner=False
            )
            holds = env_classes(algo)
            for _ in range(ITERATIONS):
                result = algo.train()
            sampled = int(result["env_runners"]["num_env_steps_sampled_lifetime"])
        finally:
            algo.stop()
    return sorted(names[node_id] for node_id in where), holds, sampled


@pytest.fixture(scope="module")
def local_lqr():
    return evaluate(LQRPolicy(), SCENARIOS, episodes=EPISODES, seed=SEED)


def _name(resources: dict) -> str:
    (name,) = (key for key in resources if key in (HEAD, WORKER, DOOMED))
    return name


def _raylet(node: Any) -> int:
    return node.all_processes[ray_constants.PROCESS_TYPE_RAYLET][0].process.pid


def _hosts_running_a_scenario() -> set[int]:
    """The raylets (parent pids) of the Ray workers running a scenario's task now."""
    hosts = set()
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            title = Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")[0]
            stat = Path(f"/proc/{entry}/stat").read_bytes()
        except OSError:
            continue
        if title == TASK_TITLE:
            hosts.add(int(stat.rsplit(b")", 1)[1].split()[1]))
    return hosts


class _Watch:
    """The raylets that ran a scenario's task during the block, polled every POLL_S; with
    ``doomed``, that node is killed (SIGKILL, no graceful stop) the first time one runs there."""

    def __init__(self, cluster: Any, doomed: Optional[Any] = None):
        self.hosts: set[int] = set()
        self.killed = False
        self._cluster = cluster
        self._doomed = doomed
        self._doomed_raylet = None if doomed is None else _raylet(doomed)
        self._error: Optional[BaseException] = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)

    def _poll(self) -> None:
        while not self._stop.is_set():
            running = _hosts_running_a_scenario()
            self.hosts |= running
            if self._doomed is not None and self._doomed_raylet in running:
                try:
                    self._cluster.remove_node(self._doomed, allow_graceful=False)
                except BaseException as exc:  # reported by the test's thread
                    self._error = exc
                    return
                self.killed = True
                self._doomed = None
            self._stop.wait(POLL_S)

    def __enter__(self) -> _Watch:
        self._thread.start()
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self._stop.set()
        self._thread.join()
        if self._error is not None:
            raise self._error


@contextmanager
def _doomed_node(cluster: Any) -> Iterator[Any]:
    """A third node for the block, removed at its end unless the block killed it."""
    node = cluster.add_node(num_cpus=1, resources={DOOMED: 1})
    cluster.wait_for_nodes()
    try:
        yield node
    finally:
        if node in cluster.worker_nodes:
            cluster.remove_node(node)


def _same_episodes(a, b) -> None:
    """Every scenario, and every episode metric equal, bit for bit (NaN where both are NaN)."""
    assert [r.name for r in a] == [r.name for r in b]
    for x, y in zip(a, b):
        np.testing.assert_equal([astuple(e) for e in x.episodes], [astuple(e) for e in y.episodes])


def test_ppo_trains_with_env_runners_on_both_nodes(trained):
    where, holds, sampled = trained
    assert where == [HEAD, WORKER]
    assert holds == ["KrangBalanceVectorEnv"] * ENV_RUNNERS
    assert sampled >= ITERATIONS * BATCH


def test_evaluate_over_the_cluster_equals_the_local_run(nodes, local_lqr):
    """Joined by the head's address, as ``krang-env evaluate --ray HOST:PORT`` joins; the
    scenarios run on both nodes. (A learned policy over Ray: ``test_rllib.py``.)"""
    with _Watch(nodes.cluster) as watch:
        on_ray = evaluate(LQRPolicy(), SCENARIOS, episodes=EPISODES, seed=SEED, ray=nodes.cluster.address)
    _same_episodes(local_lqr, on_ray)
    assert watch.hosts == {_raylet(nodes.head), _raylet(nodes.worker)}


def test_a_node_killed_during_an_evaluation_gives_the_local_numbers_or_one_error(nodes, local_lqr):
    with _doomed_node(nodes.cluster) as doomed, _Watch(nodes.cluster, doomed) as watch:
        try:
            outcome = evaluate(LQRPolicy(), SCENARIOS, episodes=EPISODES, seed=SEED, ray=nodes.cluster.address)
        except ClusterFailure as exc:
            outcome = exc
    assert watch.killed, "no scenario ran on the added node, so nothing was killed during the evaluation"
    if isinstance(outcome, ClusterFailure):
        _check_one_error(outcome, nodes.cluster.address, on_ray.TASK_RETRIES)
    else:  # Ray ran the lost scenario again on a node left
        _same_episodes(local_lqr, outcome)


def test_a_task_lost_beyond_the_retries_is_one_error_and_no_result(nodes, monkeypatch):
    monkeypatch.setattr(on_ray, "TASK_RETRIES", 0)
    with _doomed_node(nodes.cluster) as doomed, _Watch(nodes.cluster, doomed) as watch:
        with pytest.raises(ClusterFailure) as caught:
            evaluate(LQRPolicy(), SCENARIOS, episodes=EPISODES, seed=SEED, ray=nodes.cluster.address)
    assert watch.killed
    _check_one_error(caught.value, nodes.cluster.address, 0)
    # krang-env evaluate reports it as it reports a bad argument: one line, exit 2.
    assert isinstance(caught.value, USER_ERRORS)
    with redirect_stderr(io.StringIO()) as reported:
        assert user_error("krang-env evaluate", caught.value) == 2
    assert reported.getvalue() == f"krang-env evaluate: error: {caught.value}\n"


def _check_one_error(error: ClusterFailure, address: str, retries: int) -> None:
    scenario = "|".join(SCENARIOS)
    assert re.fullmatch(
        f"evaluating over the Ray cluster at '{re.escape(address)}': Ray lost the task of scenario '({scenario})' "
        r"\((NodeDiedError|WorkerCrashedError): [^;\n]+; "
        f"a lost task runs again at most {retries} times\\); the evaluation is abandoned, with no partial result",
        str(error),
    ), str(error)
