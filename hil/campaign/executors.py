"""The executor seam: a :class:`concurrent.futures.Executor` from the local process pool
or from Dask distributed (``Client.get_executor``), so the same engine drives both.

Asking for Dask never falls back to the pool: without the ``distributed`` package the
command exits 2 with the install hint, and a scheduler that cannot be reached exits 3.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import logging
import os
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import TYPE_CHECKING, Any, Protocol

from hil.campaign.worker import InfrastructureError, ignore_sigint
from hil.errors import ConfigError, TransportError

if TYPE_CHECKING:
    from concurrent.futures import Executor

INSTALL_HINT = "pip install 'pmsm-hil-bench[cluster]' (the distributed package)"
CONNECT_TIMEOUT_S = 10.0
"""How long to wait for a Dask scheduler to answer before exit 3."""


class Seam(Protocol):
    """What the engine needs of an executor."""

    description: str
    workers: int

    def executor(self) -> Executor:
        """The executor tasks go to."""

    def renew(self) -> None:
        """After runs were lost: a usable executor again (TransportError if impossible)."""

    def is_infrastructure(self, exc: BaseException) -> bool:
        """Whether a task's exception means the run was lost, not that it failed."""

    def close(self, *, interrupted: bool) -> None:
        """Release the executor (at once when interrupted)."""


class PoolSeam:
    """The local process pool (``--workers N``; the default: all cores)."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.description = f"process pool of {workers} worker{'s' * (workers != 1)}"
        self._pool: ProcessPoolExecutor | None = None

    def executor(self) -> Executor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.workers, initializer=ignore_sigint)
        return self._pool

    def renew(self) -> None:
        self.close(interrupted=True)

    def is_infrastructure(self, exc: BaseException) -> bool:
        return isinstance(exc, BrokenProcessPool | InfrastructureError)

    def close(self, *, interrupted: bool) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if interrupted or getattr(pool, "_broken", False):
            # end the running workers now (their runs are redone on resume); a broken
            # pool's survivors would otherwise keep shutdown waiting
            processes: dict[Any, Any] = getattr(pool, "_processes", None) or {}
            for process in list(processes.values()):
                with contextlib.suppress(Exception):
                    process.kill()
        pool.shutdown(wait=True, cancel_futures=True)


def _distributed(option: str) -> Any:
    try:
        import distributed  # noqa: PLC0415  (the optional cluster extra)
    except ImportError:
        raise ConfigError(f"{option} needs Dask distributed: {INSTALL_HINT}") from None
    if logging.getLogger().getEffectiveLevel() >= logging.WARNING:
        # Dask logs every connection at INFO: only its warnings, unless -v
        logging.getLogger("distributed").setLevel(logging.WARNING)
    return distributed


LOCAL_CLUSTER_CONFIG: dict[str, Any] = {
    # the workers' statistical profiler samples the running task's stack every 10 ms: a
    # few per cent of a run's wall time, for a profile nobody reads (the nanny hands this
    # config to the worker processes)
    "distributed.worker.profile.enabled": False,
    # Dask starts its workers with MALLOC_TRIM_THRESHOLD_=65536, which fixes glibc's mmap
    # threshold at 128 KiB: every large array of a run is then mapped, faulted in and
    # unmapped afresh (3x the page faults, 4x the system time, +15-25 % CPU per run
    # against a pool worker). None unsets it: the workers allocate as the pool's do.
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    # an idle 2-worker LocalCluster took 7-9 % of one core (its process, the nannies and
    # the workers together), on a machine whose two cores the runs need: most of it the
    # 20 ms event-loop tick every process keeps (it only times the loop for a warning),
    # the rest the 0.5 s system monitor, the 0.1 s memory monitor and work stealing (each
    # cell is one queued task: the scheduler hands it to the worker that frees up). With
    # these: 1.4 % (measured 2026-12-22, 10 s idle, docs' campaign throughput results).
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.scheduler.work-stealing": False,
}
"""The ``dask.config`` a ``--dask-local`` cluster starts with (measured in the docs'
campaign throughput results)."""


class DaskSeam:
    """Dask distributed: a scheduler's address or a fresh ``LocalCluster``."""

    def __init__(self, *, scheduler: str | None = None, local_workers: int = 0) -> None:
        option = "--scheduler" if scheduler else "--dask-local"
        self._dd = _distributed(option)
        self._scheduler = scheduler
        self._local_workers = local_workers
        self._cluster: Any = None
        self._client: Any = None
        self._executor: Any = None
        self.workers = local_workers
        self.description = ""
        self._connect()

    def _connect(self) -> None:
        dd = self._dd
        if self._scheduler is None:
            if self._cluster is None:
                import dask  # noqa: PLC0415  (with distributed)

                with dask.config.set(LOCAL_CLUSTER_CONFIG):
                    self._cluster = dd.LocalCluster(
                        n_workers=self._local_workers, threads_per_worker=1,
                        processes=True, dashboard_address=":0", scheduler_port=0,
                        silence_logs=logging.WARNING)
            address = self._cluster.scheduler_address
        else:
            address = self._scheduler
        try:
            self._client = dd.Client(address, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            raise TransportError(f"cannot reach the Dask scheduler at {address}: {exc}") from exc
        if self._scheduler is None:
            self._client.wait_for_workers(self._local_workers, timeout=120)
        self.workers = len(self._client.scheduler_info().get("workers", {}))
        if self.workers == 0:
            with contextlib.suppress(Exception):
                self._client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
            self.workers = len(self._client.scheduler_info().get("workers", {}))
        if self.workers == 0:
            raise TransportError(f"the Dask scheduler at {address} has no workers")
        where = "LocalCluster" if self._scheduler is None else "scheduler"
        self.description = (f"Dask {where} {address} with {self.workers} "
                            f"worker{'s' * (self.workers != 1)}")
        self._executor = self._client.get_executor(pure=False)

    def executor(self) -> Executor:
        return self._executor  # type: ignore[no-any-return]

    def renew(self) -> None:
        if self._client is not None and self._client.status == "running":
            return  # Dask reschedules lost work itself; the lost runs are resubmitted
        with contextlib.suppress(Exception):
            self._client.close()
        self._connect()

    def is_infrastructure(self, exc: BaseException) -> bool:
        dd = self._dd
        comm = getattr(dd, "comm", None)
        closed = getattr(getattr(comm, "core", None), "CommClosedError", OSError)
        return isinstance(exc, dd.KilledWorker | concurrent.futures.CancelledError |
                          closed | OSError | TimeoutError | InfrastructureError)

    def close(self, *, interrupted: bool) -> None:
        with contextlib.suppress(Exception):
            if interrupted and self._client is not None:
                self._client.cancel(list(self._client.futures.values()), force=True)
        with contextlib.suppress(Exception):
            if self._client is not None:
                self._client.close()
        with contextlib.suppress(Exception):
            if self._cluster is not None:
                self._cluster.close()
        self._client = self._cluster = None


def make_seam(*, workers: int | None, dask_local: int | None,
              scheduler: str | None) -> Seam:
    """The seam the options ask for (ConfigError for contradictory or bad values)."""
    if dask_local is not None and scheduler is not None:
        raise ConfigError("--dask-local and --scheduler exclude each other")
    if (dask_local is not None or scheduler is not None) and workers is not None:
        raise ConfigError("--workers sizes the local process pool: with Dask the cluster "
                          "has its own workers")
    if scheduler is not None:
        if not scheduler.startswith(("tcp://", "tls://", "ws://", "wss://", "inproc://")):
            raise ConfigError(f"--scheduler {scheduler!r}: expected tcp://HOST:PORT")
        return DaskSeam(scheduler=scheduler)
    if dask_local is not None:
        if dask_local < 1:
            raise ConfigError(f"--dask-local must be >= 1, got {dask_local}")
        return DaskSeam(local_workers=dask_local)
    n = workers if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise ConfigError(f"--workers must be >= 1, got {n}")
    return PoolSeam(n)
