"""Joining or starting a Ray cluster for ingest and generate, bounded in time and leaving nothing behind.

``address``: ``local`` starts an embedded Ray on this machine (``num_cpus`` CPUs, no dashboard,
its processes watched by a :mod:`synergrasp.reaper` guard, so that even a SIGKILLed driver leaves no Ray process of its own); ``auto`` joins the cluster that ``ray start``
runs on this machine (``RAY_ADDRESS``, else the address ``ray start`` recorded); ``HOST:PORT``
names a cluster's head (its GCS port, 6379 by default).

Ray's usage statistics are switched off before Ray is imported: no outbound traffic.

``ray.init`` with an unreachable address does not fail: measured with Ray 2.61, it retries for
minutes (and it rewrites 127.0.0.1 to the machine's own interface address); nor can it be bounded
in a thread (it must run in the main thread). So the head's port is first tried with a plain TCP
connect bounded by ``connect_timeout_s``, then joined from a child process given the same time
once it has imported Ray;
either failing is one :class:`~synergrasp.errors.ClusterError`, and only then does this process
call ``ray.init``.
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from synergrasp.errors import ClusterError

#: The file in which ``ray start`` records its cluster's address (what ``ray.init("auto")`` reads).
CURRENT_CLUSTER = Path("/tmp/ray/ray_current_cluster")


@dataclass(frozen=True)
class RaySettings:
    """address: local | auto | HOST:PORT; num_cpus: an embedded cluster's CPUs (None: the machine's);
    connect_timeout_s: how long reaching a cluster (or starting the embedded one's) may take."""

    address: str = "local"
    num_cpus: int | None = None
    connect_timeout_s: float = 10.0

    def __post_init__(self):
        if not self.address:
            raise ClusterError("--ray needs an address: local, auto or HOST:PORT")
        if self.connect_timeout_s <= 0:
            raise ClusterError("the Ray connect timeout must be positive")
        if self.num_cpus is not None and self.num_cpus < 1:
            raise ClusterError("an embedded Ray needs at least one CPU")


@dataclass(frozen=True)
class Cluster:
    """A connected cluster: its address, the CPUs it offers, and how long starting or joining took."""

    address: str
    cpus: int
    start_s: float


def _no_usage_stats() -> None:
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"


def _head_address(address: str) -> tuple[str, int]:
    """(host, port) of the head that ``address`` (auto or HOST:PORT) names."""
    if address == "auto":
        address = os.environ.get("RAY_ADDRESS", "")
        if not address and CURRENT_CLUSTER.is_file():
            address = CURRENT_CLUSTER.read_text().strip()
        if not address:
            raise ClusterError("--ray auto: no Ray cluster runs on this machine (start one with `ray start --head`)")
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ClusterError(f"--ray {address!r}: expected local, auto or HOST:PORT")
    return host.strip("[]"), int(port)


def _reachable(host: str, port: int, timeout_s: float) -> None:
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        why = "timed out" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise ClusterError(f"cannot reach the Ray cluster at {host}:{port} ({why}; "
                              f"gave up after {timeout_s:g} s)") from None


#: Seconds the probe may take to start Python and import Ray, before its connect timeout starts: a
#: loaded machine can take longer than the 10 s default just to import Ray, and that is no answer
#: from the cluster.
_IMPORT_ALLOWANCE_S = 120.0


def _probe(address: str, timeout_s: float) -> None:
    """Join the cluster at ``address`` from a child process given ``timeout_s`` once Ray is imported
    there: ``ray.init`` cannot be bounded in this process (it must run in the main thread, and
    blocks there in C++)."""
    code = ("import os, sys; os.environ['RAY_USAGE_STATS_ENABLED'] = '0'; import logging, ray; "
            "print('imported', flush=True); "
            "ray.init(address=sys.argv[1], log_to_driver=False, logging_level=logging.ERROR); ray.shutdown()")
    with tempfile.TemporaryFile("w+") as errors, subprocess.Popen(
            [sys.executable, "-c", code, address], stdout=subprocess.PIPE, stderr=errors, text=True,
            env={**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}) as child:
        try:
            if not select.select([child.stdout], [], [], _IMPORT_ALLOWANCE_S)[0]:
                raise subprocess.TimeoutExpired(child.args, _IMPORT_ALLOWANCE_S)
            child.stdout.readline()  # "imported", or "" when the import failed (its error follows)
            child.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
            raise ClusterError(f"cannot join the Ray cluster at {address}: no answer within {timeout_s:g} s") from None
        errors.seek(0)
        lines = [ln for ln in errors.read().strip().splitlines() if ln.strip()]
    if child.returncode != 0:
        raise ClusterError(f"cannot join the Ray cluster at {address}: {lines[-1] if lines else 'ray.init failed'}")


@contextlib.contextmanager
def connect(settings: RaySettings) -> Iterator[Cluster]:
    """Start or join the cluster for the block; Ray is shut down after it, whatever happens."""
    _no_usage_stats()
    t0 = time.perf_counter()
    guard = None
    try:
        if settings.address == "local":
            from synergrasp import reaper

            guard = reaper.start()
            import ray

            ray.init(address="local", num_cpus=settings.num_cpus or os.cpu_count(), include_dashboard=False,
                     log_to_driver=False, logging_level=logging.ERROR)
        else:
            host, port = _head_address(settings.address)
            _reachable(host, port, settings.connect_timeout_s)
            _probe(settings.address, settings.connect_timeout_s)
            import ray

            ray.init(address=settings.address, log_to_driver=False, logging_level=logging.ERROR)

        cpus = int(ray.cluster_resources().get("CPU", 0))
        if cpus < 1:
            raise ClusterError(f"the Ray cluster at {settings.address} offers no CPU")
        yield Cluster(settings.address, cpus, time.perf_counter() - t0)
    finally:
        if "ray" in sys.modules:
            import ray

            if ray.is_initialized():
                ray.shutdown()
        if guard is not None:
            guard.stop()
