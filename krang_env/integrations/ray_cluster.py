"""Joining Ray: a local Ray on this machine, or an existing cluster by its address.

Everything in krang-env that runs on Ray (``evaluate(..., ray=...)``, ``krang-env evaluate
--ray``, ``baselines/train_rllib.py``) goes through :func:`ray_session`, so that a bad address
gives one clear error and a session this process started is always shut down, leaving no Ray
processes behind. Work that the cluster loses beyond Ray's retries (a node or a worker died)
is :class:`ClusterFailure`, one error instead of Ray's own.

Ray is optional (``pip install "krang-env[rllib]"``); ``import krang_env`` never needs it.
"""

from __future__ import annotations

import socket
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, Optional, Union

from krang_env.extras import install_hint

__all__ = ["ClusterFailure", "ClusterUnreachable", "import_ray", "ray_session"]

#: ``address`` values that mean "start a local Ray on this machine".
LOCAL = (True, None, "local")

#: Seconds to wait for a cluster's port to answer before calling it unreachable (Ray itself
#: retries for minutes).
PROBE_TIMEOUT_S = 5.0


class ClusterUnreachable(ValueError):
    """No Ray cluster answers at the given address. The message names the address."""


class ClusterFailure(ConnectionError):
    """Ray lost a task (its worker or its node died) more often than it runs one again: the
    work is abandoned and nothing of it is returned. The message names the cluster, the task
    and what Ray reported. A ``ConnectionError`` (an ``OSError``), so that the commands report
    it in one line, as they report an unreachable file."""


def import_ray(feature: str) -> Any:
    """The ``ray`` module, or an ImportError with the install hint for ``feature``."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError(install_hint(exc, feature) or str(exc), name=exc.name) from None
    return ray


def _describe(address: Union[bool, str, None]) -> str:
    return "a local Ray" if address in LOCAL else f"the Ray cluster at {address!r}"


def _probe(address: str) -> None:
    """Fail fast when nothing listens at a ``HOST:PORT`` or ``ray://HOST:PORT`` address
    (``auto`` is resolved by Ray itself, which fails fast without a local cluster)."""
    target = address[len("ray://") :] if address.startswith("ray://") else address
    host, sep, port = target.rpartition(":")
    if address == "auto":
        return
    if not sep or not host or not port.isdigit():
        raise ClusterUnreachable(f"address must be auto, HOST:PORT or ray://HOST:PORT, got {address!r}")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=PROBE_TIMEOUT_S).close()
    except OSError as exc:
        raise ClusterUnreachable(
            f"cannot reach {_describe(address)} ({exc.strerror or exc}); start a head with 'ray start --head' "
            "and pass its address (HOST:6379, ray://HOST:10001 or auto)"
        ) from None


@contextmanager
def ray_session(
    address: Union[bool, str, None] = None,
    num_cpus: Optional[int] = None,
    feature: str = "running on Ray",
) -> Iterator[Any]:
    """Connect to Ray for the duration of a ``with`` block and yield the ``ray`` module.

    Args:
        address: ``None``, ``True`` or ``"local"``: start a local Ray on this machine;
            ``"auto"``: the cluster that ``ray start`` started on this machine; ``"HOST:PORT"``
            (the head's GCS address) or ``"ray://HOST:10001"`` (Ray Client): that cluster.
        num_cpus: CPUs a local Ray may use (``None``: all); ignored when joining a cluster,
            whose nodes declared their own.
        feature: what needs Ray, for the install hint.

    If Ray is already initialised in this process (by the caller), that session is used and
    left running. Otherwise the session started here is shut down on leaving the block, also
    when the block raises.

    Raises:
        ClusterUnreachable: nothing answers at ``address``.
        ImportError: Ray is not installed (with the install hint).
    """
    ray = import_ray(feature)
    if ray.is_initialized():
        yield ray
        return
    if not (address in LOCAL or (isinstance(address, str) and address)):
        raise ValueError(
            f"address must be None, True, 'local', 'auto', 'HOST:PORT' or 'ray://HOST:PORT', got {address!r}"
        )
    kwargs: dict[str, Any] = {"include_dashboard": False, "logging_level": "ERROR", "log_to_driver": False}
    if address in LOCAL:
        kwargs["num_cpus"] = num_cpus
    else:
        _probe(str(address))
        kwargs["address"] = address
    try:
        ray.init(**kwargs)
    except Exception as exc:  # Ray raises ConnectionError, RuntimeError or gRPC errors by case
        ray.shutdown()
        first_line = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise ClusterUnreachable(
            f"cannot reach {_describe(address)} ({first_line}); start a head with 'ray start --head' "
            "and pass its address (HOST:6379, ray://HOST:10001 or auto)"
        ) from None
    try:
        yield ray
    finally:
        ray.shutdown()
