"""Running the inputs on a Ray cluster (``--cluster``): the address, the connection, one task per input."""

from __future__ import annotations

import contextlib
import os
import socket
import sys
from collections.abc import Iterator
from typing import Any

from mocanet_anim.batch.worker import JobSpec, ray_task
from mocanet_anim.errors import InputError
from mocanet_anim.export_job import Planned

CLUSTER_EXTRA = 'pip install "mocanet-anim[cluster]"'
#: a Ray task whose worker process dies (killed, out of memory, node lost) is run again this often
RAY_MAX_RETRIES = 3


def parse_cluster(address: str) -> tuple[str, tuple[str, int] | None]:
    """``--cluster`` -> (the address for ``ray.init``, the (host, port) to check first or None)."""
    a = address.strip()
    if a in ("auto", "ray"):
        return "auto", None
    client = a.startswith("ray://")
    hostport = a[len("ray://") :] if client else a
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(
            f"--cluster {address}: give 'auto', HOST:PORT (the head's 'ray start --head --port') "
            "or ray://HOST:PORT (Ray Client, port 10001)"
        )
    return a, (host.strip("[]"), int(port))


def import_ray():
    """The ``ray`` module, or a one-line error naming the extra."""
    try:
        import ray  # noqa: PLC0415
    except ImportError:
        raise InputError(f"--cluster needs Ray, which is not installed: {CLUSTER_EXTRA}") from None
    return ray


def connect_ray(address: str) -> Any:
    """Connect this process to the Ray cluster at ``address`` (see :func:`parse_cluster`); one-line errors."""
    init_address, check = parse_cluster(address)
    ray = import_ray()
    if check is not None:
        try:
            socket.create_connection(check, timeout=5).close()
        except OSError as exc:
            why = exc.strerror or type(exc).__name__
            raise InputError(
                f"--cluster {address}: no Ray cluster answers at {check[0]}:{check[1]} ({why}); "
                "start one with 'ray start --head' or check the address"
            ) from None
    import logging  # noqa: PLC0415

    try:
        with _quiet_stderr():
            ray.init(address=init_address, logging_level=logging.ERROR, log_to_driver=False)
    except Exception as exc:  # noqa: BLE001 - ray raises ConnectionError, RuntimeError, grpc errors...
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise InputError(f"--cluster {address}: could not connect to the Ray cluster: {first}") from None
    return ray


@contextlib.contextmanager
def _quiet_stderr() -> Iterator[None]:
    """Ray's connection banner goes to the C-level stderr; hide it (errors are raised, not printed)."""
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):
        yield
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
        yield
    finally:
        sys.stderr.flush()
        os.dup2(saved, fd)
        os.close(saved)


def _ray(items: list[Planned], spec: JobSpec, ray: Any) -> Iterator[dict[str, Any]]:
    remote = ray.remote(num_cpus=1, max_retries=RAY_MAX_RETRIES, retry_exceptions=False)(ray_task)
    spec_ref = ray.put(spec)
    cwd = os.getcwd()
    refs = [remote.remote(spec_ref, item, cwd) for item in items]
    for item, ref in zip(items, refs):
        try:
            yield ray.get(ref)
        except ray.exceptions.RayError as exc:
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            yield {
                "event": "failed",
                "input": str(item.source),
                "error": f"{item.source}: lost on the cluster after {RAY_MAX_RETRIES} retries ({type(exc).__name__}: {first})",
            }
