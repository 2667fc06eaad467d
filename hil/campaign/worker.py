"""One campaign cell on whichever worker got it: config + seed -> its row.

The task carries everything (the config document, the parsed fault schedule): a worker
reads no campaign file, so a Dask worker on another machine runs it as well. Offline runs
go through the same calls as ``hil simulate`` (the closed loop, ``metrics.json``'s keys,
the fault report); lockstep runs are ``hil bench --mode lockstep`` in a child process. The
row's verdict comes from :func:`hil.campaign.criteria.judge` on a
:class:`~hil.testing.result.BenchRun`, as a pytest case judges it.
"""

from __future__ import annotations

import contextlib
import functools
import io
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.campaign import tomlw
from hil.campaign.criteria import judge
from hil.errors import BenchError, TransportError
from hil.testing.result import BenchRun

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator

    from numpy.typing import NDArray

    from hil.campaign.cells import CellTask
    from hil.config import BenchConfig
    from hil.link.codec import Codec
    from hil.runtime.offline import MemorySink, RunResult

LOCKSTEP_TIMEOUT_S = 3600.0
"""A lockstep child that has not ended after this long is killed (a hung bus)."""


class InfrastructureError(TransportError):
    """The run could not be carried out (its bus or its process failed), not judged."""


def worker_name() -> str:
    """Where this runs: the Dask worker's address, else ``host:pid``."""
    if "distributed" in sys.modules:
        from distributed import get_worker  # noqa: PLC0415

        with contextlib.suppress(ValueError):
            return str(get_worker().address)
    return f"{socket.gethostname()}:{os.getpid()}"


def ignore_sigint() -> None:
    """Pool initializer: a terminal's Ctrl-C reaches the whole process group; the
    campaign's own process handles it (and ends the workers), not each worker. SIGTERM and
    SIGHUP end a worker at once (a forked worker inherits ``hil``'s handlers, which would
    turn the pool's terminate into an exception the worker survives)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGHUP, signal.SIG_DFL)


def clean(value: Any) -> Any:
    """NaN and inf as None, tuples as lists: the row as ``metrics.json`` has it."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, np.generic):
        return clean(value.item())
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [clean(v) for v in value]
    return value


def run_cell(task: CellTask) -> dict[str, Any]:
    """Run one cell; its row: ``passed``, ``status``, ``message``, ``metrics``, ``worker``,
    ``run_wall_s`` and ``files`` (name -> bytes, written under ``runs/<cell>/``)."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {"cell": task.cell, "worker": worker_name()}
    try:
        config = task.build()
        if task.mode == "offline":
            run, files = _offline(task, config)
        else:
            run, files = _lockstep(task, config)
    except InfrastructureError:
        raise
    except BenchError as exc:  # the run itself failed (numerics, a config check, ...)
        row.update(passed=False, status="error", message=str(exc), metrics={}, files={})
    else:
        passed, message = judge(run, task.criteria)
        row.update(passed=passed, status="passed" if passed else "failed", message=message,
                   metrics=run.metrics, files=files if task.keep_trace else {})
    row["run_wall_s"] = time.perf_counter() - t0
    return row


class LazyTrace(Mapping[str, "NDArray[Any]"]):
    """A run's trace columns, built on first use: criteria on metrics alone (and a
    campaign without criteria or kept traces) never pay for them."""

    def __init__(self, build: Callable[[], dict[str, NDArray[Any]]]) -> None:
        self._build = build
        self._columns: dict[str, NDArray[Any]] | None = None

    def _get(self) -> dict[str, NDArray[Any]]:
        if self._columns is None:
            self._columns = self._build()
        return self._columns

    def __getitem__(self, name: str) -> NDArray[Any]:
        return self._get()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._get())

    def __len__(self) -> int:
        return len(self._get())


def _npz_bytes(trace: Mapping[str, NDArray[Any]]) -> bytes:
    buffer = io.BytesIO()
    columns: dict[str, Any] = dict(trace)
    np.savez_compressed(buffer, **columns)
    return buffer.getvalue()


@functools.lru_cache(maxsize=4)
def process_codec(node_id: int) -> Codec:
    """This process's codec of the DBC for ``node_id``, loaded and compiled once (about
    0.1 s, as long as a short run's closed loop): each run takes a :meth:`~Codec.sibling`
    of it (its own transmit counters). A pool forked after :func:`warm_up` inherits it."""
    from hil.link.codec import Codec  # noqa: PLC0415  (worker-side)

    return Codec(node_id=node_id)


def warm_up(config: BenchConfig) -> None:
    """Compile (or load) the kernels and the codec once in this process, with a two-step
    run of ``config``: a pool's forked workers inherit both instead of each loading them."""
    from hil.runtime.offline import simulate  # noqa: PLC0415

    simulate(config.with_duration(config.control_period * 2),
             codec=process_codec(config.bus.node_id).sibling())


def simulate_in_memory(config: BenchConfig) -> tuple[RunResult, MemorySink]:
    """The offline run of ``config`` with this process's codec, its chunks kept as they
    are (:meth:`~hil.runtime.offline.MemorySink.tables` joins them once; no column is
    copied out into logs and stacked back): what a campaign cell and a sweep point run."""
    from hil.runtime.offline import MemorySink, simulate  # noqa: PLC0415  (worker-side)

    sink = MemorySink()
    result = simulate(config, sink=sink, codec=process_codec(config.bus.node_id).sibling())
    return result, sink


def _offline(task: CellTask, config: BenchConfig) -> tuple[BenchRun, dict[str, bytes]]:
    from hil.faults.run_faults import add_fault_section  # noqa: PLC0415  (worker-side)
    from hil.report.metrics import table_metrics  # noqa: PLC0415
    from hil.report.outputs import trace_of_tables  # noqa: PLC0415

    result, sink = simulate_in_memory(config)
    rows, samples, record = sink.tables()
    metrics = table_metrics(config, rows, samples, record, sink.leg_transitions,
                            result.loop_wall_s, profile=result.profile,
                            plant_intervals=result.plant_intervals)
    if config.faults:  # as hil simulate reports a fault run
        add_fault_section(metrics, config, rows, samples, link_faults=result.link_faults,
                          physical=result.physical_faults, watchdog_step=result.watchdog_step)
    metrics = clean(metrics)
    trace = LazyTrace(lambda: trace_of_tables(config, rows, record))
    run = BenchRun(name=task.cell, mode="offline", artifacts=Path(task.artifacts),
                   trace=trace, metrics=metrics, timing=None, drive=clean(result.drive))
    # the compressed trace costs about as much as the closed loop: only when it is kept
    files = {"trace.npz": _npz_bytes(trace),
             "drive.json": json.dumps(run.drive, indent=2).encode("utf-8")
             } if task.keep_trace else {}
    return run, files


def _lockstep(task: CellTask, config: BenchConfig) -> tuple[BenchRun, dict[str, bytes]]:
    with tempfile.TemporaryDirectory(prefix=f"hil-campaign-{task.cell}-") as tmp:
        folder = Path(tmp)
        cfg = folder / "config.toml"
        cfg.write_text(tomlw.dumps(task.document), encoding="utf-8")
        out = folder / "run"
        cmd = [sys.executable, "-m", "hil.cli.main", "bench", str(cfg), "--out", str(out),
               "--mode", "lockstep", "--no-progress", "--seed", str(config.scenario.seed),
               "--duration", repr(config.scenario.duration)]
        cmd += list(task.fault_args)  # as offline: the same sources, the same echo
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, check=False,
                                  timeout=LOCKSTEP_TIMEOUT_S, cwd=folder)
        except subprocess.TimeoutExpired as exc:
            raise InfrastructureError(f"hil bench of cell {task.cell} hung: killed after "
                                      f"{LOCKSTEP_TIMEOUT_S:g} s") from exc
        tail = "\n".join(proc.stderr.strip().splitlines()[-8:])
        if proc.returncode == 3 or proc.returncode < 0:
            raise InfrastructureError(f"hil bench of cell {task.cell} exited "
                                      f"{proc.returncode} (bus or peer failure):\n{tail}")
        if proc.returncode not in (0, 1) or not (out / "trace.npz").exists():
            raise BenchError(f"hil bench exited {proc.returncode}:\n{tail}")
        run = BenchRun.load(out, name=task.cell, mode="lockstep", exit_code=proc.returncode)
        files = {name: (out / name).read_bytes()
                 for name in ("trace.npz", "drive.json", "timing.json", "manifest.json")
                 if (out / name).exists()}
    return replace(run, artifacts=Path(task.artifacts)), files
