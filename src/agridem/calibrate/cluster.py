"""The Dask side of a campaign: a LocalCluster sized to the machine, or an existing cluster.

* :func:`local_cluster`: ``workers`` processes (default: one per core), each running
  one task at a time (Dask ``threads_per_worker=1``: the numba threads inside a task
  are the parallelism within it), no dashboard, quiet logs; every worker is tied to
  the driver (:class:`DieWithDriver`), so a driver killed with ``kill -9`` leaves no
  worker computing alone.
* :func:`connect`: a :class:`distributed.Client` on ``scheduler`` (an address such as
  ``tcp://10.0.0.5:8786``; a dask-jobqueue cluster's ``scheduler_address``).
"""
from __future__ import annotations

import logging
import os

from distributed import Client, LocalCluster
from distributed.diagnostics.plugin import WorkerPlugin

from agridem.errors import ConfigError

__all__ = ["local_cluster", "connect", "DieWithDriver", "default_layout"]


class DieWithDriver(WorkerPlugin):
    """A LocalCluster worker ends with SIGTERM when the driver process dies.

    Same tie as the lab's process pools (:func:`agridem.workers.die_with_parent`);
    a worker whose parent is not the driver (a remote cluster) is left alone.
    """

    name = "agridem-die-with-driver"

    def __init__(self, driver_pid: int):
        self.driver_pid = driver_pid

    def setup(self, worker) -> None:
        from agridem.workers import die_with_parent

        if os.getppid() == self.driver_pid:
            die_with_parent(self.driver_pid)


def machine_cores() -> int:
    """The cores this process may use (its CPU affinity: a batch job's share), else all."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def default_layout(workers: int | None, threads: int | None) -> tuple[int, int]:
    """(worker processes, numba threads each): all cores, one thread each by default.

    With only ``workers`` given the cores are shared out (``cores // workers``); with
    only ``threads``, ``cores // threads`` workers.
    """
    cores = machine_cores()
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise ConfigError(f"workers = {workers} is out of range (an integer >= 1)")
    if threads is not None and (not isinstance(threads, int) or threads < 1):
        raise ConfigError(f"threads_per_worker = {threads} is out of range (an integer >= 1)")
    if workers is None:
        workers = max(1, cores // (threads or 1))
    if threads is None:
        threads = max(1, cores // workers)
    return workers, threads


def local_cluster(workers: int) -> tuple[LocalCluster, Client]:
    """A LocalCluster of ``workers`` processes and a client on it."""
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=":0", silence_logs=logging.ERROR)
    client = Client(cluster)
    client.register_plugin(DieWithDriver(os.getpid()))
    return cluster, client


def connect(scheduler: str, timeout_s: float = 30.0) -> Client:
    """A client on the Dask scheduler at ``scheduler``, or a one-line error."""
    try:
        return Client(scheduler, timeout=timeout_s)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(f"scheduler = {scheduler!r}: cannot connect to a Dask scheduler there "
                          f"({' '.join(str(exc).split()) or type(exc).__name__})") from None
