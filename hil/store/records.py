"""What the nodes of a run record, and how they stream it to disk.

Each node owns its records and appends them, in chunks, to raw float64 tables in its
``--out`` folder (``plant_rows.f64``, ``plant_samples.f64``, ``plant_ticks.f64``,
``plant_latency.f64``, ``firmware_record.f64``) plus a small status JSON rewritten
atomically at every flush; memory stays flat however long the run, and whatever
kills a node, the orchestrator assembles the outputs of the steps it completed.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import queue
import resource
import threading
from dataclasses import asdict, dataclass, field, fields
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from hil.errors import BenchError, DiskFullError, TransportError

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator
    from pathlib import Path

    from numpy.typing import NDArray

    from firmware_model.signals import FirmwareLog


@dataclass(slots=True)
class FirmwareRecord:
    """The firmware's log, one entry per step, plus the wall time of each step (ns)."""

    theta_ref: list[float] = field(default_factory=list)
    omega_ref: list[float] = field(default_factory=list)
    theta_hat: list[float] = field(default_factory=list)
    omega_hat: list[float] = field(default_factory=list)
    t_load_hat: list[float] = field(default_factory=list)
    cost: list[float] = field(default_factory=list)
    step_ns: list[int] = field(default_factory=list)
    profile: list[tuple[float, float, float, float]] = field(default_factory=list)
    """The reference segments the firmware executed (t s, theta rad, omega rad/s,
    alpha rad/s^2): the reference tracking errors are computed against."""
    drive: dict[str, Any] = field(default_factory=dict)
    """The drive's report (:func:`hil.runtime.sequencer.drive_report`), drive.json."""
    last: tuple[float, ...] = ()
    """The newest entry (kept across :meth:`take_rows`, for :meth:`hold`)."""
    taken: int = 0
    """Entries already handed out by :meth:`take_rows` (streamed to disk)."""

    def hold(self, periods: int) -> None:
        """Repeat the last entry for ``periods`` control periods without a measurement
        (lost on the link), with ``step_ns`` -1: one entry per control period stays."""
        if not self.last:
            return
        for name, value in zip(RECORD_COLUMNS[:-1], self.last, strict=True):
            column: list[float] = getattr(self, name)
            column.extend([value] * periods)
        self.step_ns.extend([-1] * periods)

    def append(self, log: FirmwareLog, step_ns: int) -> None:
        """Add the log of one firmware step and its wall time (ns)."""
        self.theta_ref.append(log.theta_ref)
        self.omega_ref.append(log.omega_ref)
        self.theta_hat.append(log.theta_hat)
        self.omega_hat.append(log.omega_hat)
        self.t_load_hat.append(log.t_load_hat)
        self.cost.append(log.cost)
        self.step_ns.append(step_ns)
        self.last = (log.theta_ref, log.omega_ref, log.theta_hat, log.omega_hat,
                     log.t_load_hat, log.cost)

    def __len__(self) -> int:
        return len(self.theta_ref)

    def take_rows(self) -> NDArray[np.float64]:
        """The entries so far as ``(n, 7)`` rows (:data:`RECORD_COLUMNS`); then cleared."""
        table = np.empty((len(self.theta_ref), len(RECORD_COLUMNS)))
        for i, name in enumerate(RECORD_COLUMNS):
            table[:, i] = getattr(self, name)
            getattr(self, name).clear()
        self.taken += table.shape[0]
        return table

    def pad_to(self, steps: int) -> None:
        """Fill steps the firmware never handled (lost measurements) up to ``steps`` rows
        in all (those already taken by :meth:`take_rows` included).

        A padded row repeats the firmware's last log (what it last knew; NaN before its
        first step) with ``step_ns = -1``, so the trace keeps one row per control step and
        the compute-time statistics skip it.
        """
        missing = steps - self.taken - len(self.theta_ref)
        if missing <= 0:
            return
        last = self.last or (float("nan"),) * (len(RECORD_COLUMNS) - 1)
        for name, value in zip(RECORD_COLUMNS[:-1], last, strict=True):
            column: list[float] = getattr(self, name)
            column.extend([value] * missing)
        self.step_ns.extend([-1] * missing)


RECORD_COLUMNS = ("theta_ref", "omega_ref", "theta_hat", "omega_hat", "t_load_hat", "cost",
                  "step_ns")
"""Columns of ``firmware_record.f64`` (step_ns stored as float64: exact below 2**53 ns)."""
TIMING_COLUMNS = ("tick", "late_us", "busy_us", "latency_us")
"""The plant's timing samples, one file ``plant_<name>.f64`` each: tick start (s,
monotonic), lateness and busy time of each tick, latency of each command (wall µs)."""

PLANT_ROWS = "plant_rows.f64"
PLANT_SAMPLES = "plant_samples.f64"
PLANT_STATUS = "plant_status.json"
FIRMWARE_RECORD = "firmware_record.f64"
FIRMWARE_STATUS = "firmware_status.json"
NODE_FILES = (PLANT_ROWS, PLANT_SAMPLES, PLANT_STATUS, FIRMWARE_RECORD, FIRMWARE_STATUS,
              *(f"plant_{name}.f64" for name in TIMING_COLUMNS))
"""Every file a node streams into its ``--out`` folder."""

FLUSH_STEPS = 4096
"""A node writes its buffered rows to disk at least every this many steps ..."""
FLUSH_PERIOD_S = 0.25
"""... and at least this often (wall s), so a node killed outright loses at most that."""


def _disk_error(path: Path, exc: OSError) -> BenchError:
    if exc.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT):
        return DiskFullError(f"cannot write {path}: {exc.strerror}")
    return TransportError(f"cannot write {path}: {exc.strerror or exc}")


class TableWriter:
    """An append-only table of float64 rows, ``width`` columns, no header.

    Each :meth:`append` hands whole rows to the kernel (``os.write``), so they survive
    the writer being killed; a reader ignores a torn last row. A write that fails (disk
    full) is cut back to the last whole row and the table takes no more. Errors are
    :class:`DiskFullError` (no space, file-size limit) or :class:`TransportError`.
    """

    def __init__(self, path: Path, width: int) -> None:
        self.path = path
        self.width = width
        self.rows = 0
        self._failed: OSError | None = None
        try:
            self._fd: int | None = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        except OSError as exc:
            raise _disk_error(path, exc) from exc

    def append(self, rows: NDArray[np.float64]) -> None:
        """Append ``rows`` (shape ``(n, width)`` or flat ``n * width``)."""
        if self._fd is None:
            raise ValueError(f"{self.path} is closed")
        if self._failed is not None:  # after a failed write the table stays as it was
            raise _disk_error(self.path, self._failed)
        data = np.ascontiguousarray(rows, dtype=np.float64).tobytes()
        if len(data) % (8 * self.width):
            raise ValueError(f"{self.path}: {len(data) // 8} values are not whole rows of "
                             f"{self.width}")
        view = memoryview(data)
        try:
            while view:
                view = view[os.write(self._fd, view):]
        except OSError as exc:
            # cut a torn row off, so that the table keeps whole rows only
            self._failed = exc
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, self.rows * 8 * self.width)
            raise _disk_error(self.path, exc) from exc
        self.rows += len(data) // (8 * self.width)

    def close(self) -> None:
        """Close the file (idempotent)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


class BackgroundWriter:
    """Runs a node's disk writes on a thread of their own, one after the other, so that a
    write the kernel holds up never holds up the control loop (on this kind of virtual
    machine rewriting a status file took 2 ms typically and 50-110 ms at times).

    :meth:`submit` hands a write over; :meth:`wait` returns when every write handed over is
    done; :meth:`run` does either. The first error a write raises is raised again by the
    next :meth:`submit` or :meth:`wait` (and the writes after it are skipped: a table that
    failed takes no more).

    >>> done = []
    >>> writer = BackgroundWriter("example")
    >>> writer.submit(lambda: done.append(1))
    >>> writer.wait(); done
    [1]
    >>> writer.close()
    """

    def __init__(self, name: str, on_start: Callable[[], None] | None = None) -> None:
        self.name = name
        self._on_start = on_start  # run first on the thread (a node: its priority)
        self._jobs: queue.Queue[Callable[[], None] | None] = queue.Queue()
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None

    def submit(self, job: Callable[[], None]) -> None:
        """Hand ``job`` over (raises the error of an earlier write, if one failed)."""
        self._raise()
        if self._thread is None:
            self._thread = threading.Thread(target=self._work, name=self.name, daemon=True)
            self._thread.start()
        self._jobs.put(job)

    def run(self, job: Callable[[], None], *, background: bool) -> None:
        """``job`` handed over (``background``), or run here once every write handed over
        before is done (a node's last flush)."""
        if background:
            self.submit(job)
        else:
            self.wait()
            job()

    def wait(self) -> None:
        """Return when every write handed over is done (raises the first error)."""
        if self._thread is not None:
            self._jobs.join()
        self._raise()

    def close(self) -> None:
        """Finish the writes handed over and end the thread (idempotent; raises nothing:
        the error, if any, was raised by :meth:`wait` or is seen by the last flush)."""
        thread, self._thread = self._thread, None
        if thread is not None:
            self._jobs.put(None)
            thread.join()

    def _raise(self) -> None:
        if self._error is not None:
            raise self._error

    def _work(self) -> None:
        if self._on_start is not None:
            self._on_start()
        while True:
            job = self._jobs.get()
            try:
                if job is None:
                    return
                if self._error is None:
                    try:
                        job()
                    except BaseException as exc:  # raised again in the loop's thread
                        self._error = exc
            finally:
                self._jobs.task_done()


class Table(Protocol):
    """Rows of a run's table, read in slices (on disk or in memory)."""

    @property
    def rows(self) -> int:
        """Number of complete rows."""

    @property
    def width(self) -> int:
        """Columns per row."""

    def read(self, start: int, stop: int) -> NDArray[np.float64]:
        """Rows ``start..stop-1`` as a ``(n, width)`` float64 array."""


class ArrayTable:
    """A table held in memory (a run returned by :func:`~hil.runtime.offline.simulate`)."""

    def __init__(self, data: NDArray[np.float64]) -> None:
        self.data = np.asarray(data, dtype=np.float64)
        if self.data.ndim != 2:
            raise ValueError("an ArrayTable is 2-D")

    @property
    def rows(self) -> int:
        return int(self.data.shape[0])

    @property
    def width(self) -> int:
        return int(self.data.shape[1])

    def read(self, start: int, stop: int) -> NDArray[np.float64]:
        return self.data[start:stop]


class FileTable:
    """A table a :class:`TableWriter` wrote (complete rows only; a missing file is empty)."""

    def __init__(self, path: Path, width: int, rows: int | None = None) -> None:
        self.path = path
        self._width = width
        try:
            size = path.stat().st_size
        except FileNotFoundError:
            size = 0
        whole = size // (8 * width)
        self._rows = whole if rows is None else min(rows, whole)

    @property
    def rows(self) -> int:
        return self._rows

    @property
    def width(self) -> int:
        return self._width

    def read(self, start: int, stop: int) -> NDArray[np.float64]:
        stop = min(stop, self._rows)
        if stop <= start:
            return np.empty((0, self._width))
        count = (stop - start) * self._width
        data = np.fromfile(self.path, dtype=np.float64, count=count,
                           offset=start * self._width * 8)
        return data.reshape(-1, self._width)


def hold_record_tail(work: Path, steps: int) -> int:
    """Extend ``work``'s firmware record to ``steps`` rows by holding its last row.

    The periods after the firmware's last measurement (the last ones lost on the link)
    had no firmware step: its belief held, ``step_ns`` -1, one row per control period,
    as the offline loop records a lost measurement. Returns the rows added.
    """
    path = work / FIRMWARE_RECORD
    width = len(RECORD_COLUMNS)
    table = FileTable(path, width)
    missing = steps - table.rows
    if table.rows == 0 or missing <= 0:
        return 0
    last = table.read(table.rows - 1, table.rows)[0].copy()
    last[width - 1] = -1.0
    data = np.tile(last, missing).tobytes()
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND)
        try:
            os.ftruncate(fd, table.rows * 8 * width)  # drop a torn row first
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
        finally:
            os.close(fd)
    except OSError as exc:
        raise _disk_error(path, exc) from exc
    return missing


def read_padded(table: Table, start: int, stop: int) -> NDArray[np.float64]:
    """Rows ``start..stop-1``; rows past the table's end are NaN (a node that stopped
    before the other: its columns of the steps it did not see)."""
    block = table.read(start, min(stop, table.rows))
    missing = (stop - start) - block.shape[0]
    if missing <= 0:
        return block
    return np.vstack([block, np.full((missing, table.width), np.nan)])


def column(table: Table, index: int, stop: int | None = None,
           block: int = 8192) -> NDArray[np.float64]:
    """One column of the first ``stop`` rows (all by default), read block by block."""
    stop = table.rows if stop is None else min(stop, table.rows)
    out = np.empty(max(stop, 0))
    for start, part in zip(range(0, stop, block), column_blocks(table, index, stop, block)(),
                           strict=True):
        out[start:start + part.size] = part
    return out


class CellColumn:
    """One column of a table read cell by cell (``column[i]``): a few values of a long
    table without reading all of it."""

    def __init__(self, table: Table, index: int = 0, scale: float = 1.0) -> None:
        self._table = table
        self._index = index
        self._scale = scale

    def __len__(self) -> int:
        return self._table.rows

    def __getitem__(self, row: int, /) -> float:
        if not 0 <= row < self._table.rows:
            raise IndexError(row)
        return float(self._table.read(row, row + 1)[0, self._index]) * self._scale


def column_blocks(table: Table, index: int, stop: int | None = None,
                  block: int = 8192) -> Callable[[], Iterator[NDArray[np.float64]]]:
    """One column of the first ``stop`` rows as a re-readable source of blocks (each
    call reads it anew): statistics over a run's length without holding the column."""
    end = table.rows if stop is None else min(stop, table.rows)

    def blocks() -> Iterator[NDArray[np.float64]]:
        for start in range(0, end, block):
            yield table.read(start, min(end, start + block))[:, index].copy()
    return blocks


def write_status(path: Path, status: dict[str, Any]) -> None:
    """Write a node's status JSON atomically (temporary file, rename; removed on failure)."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_text(json.dumps(status), encoding="utf-8")
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise _disk_error(path, exc) from exc


def read_status(path: Path) -> dict[str, Any]:
    """A node's last status (empty when it never wrote one)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def peak_rss_mib() -> float:
    """Peak resident set size of this process so far (MiB; Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


@dataclass(slots=True)
class LinkCounters:
    """Frame-integrity counters of one receiving node."""

    lost: int = 0
    duplicate: int = 0
    out_of_order: int = 0
    corrupt: int = 0
    unknown_id: int = 0
    sync: int = 0
    """Frames dropped while the E2E receiver synchronised to a new counter sequence."""
    resyncs: int = 0
    """New counter sequences adopted (E2E SYNC -> VALID)."""
    gaps: int = 0
    """Firmware: measurement counter gaps its time base bridged."""
    gap_periods: int = 0
    """Firmware: control periods those gaps spanned without a measurement."""
    safe_state_requests: int = 0
    """Firmware: commands sent with ``enable = 0`` (invalid measurements in a row)."""
    error_frames: int = 0
    """CAN error frames received (a bus or a controller in trouble; never used)."""

    def as_array(self) -> np.ndarray[Any, Any]:
        """The counters as an int64 array (for .npz)."""
        return np.asarray([self.lost, self.duplicate, self.out_of_order, self.corrupt,
                           self.unknown_id, self.sync, self.resyncs, self.gaps,
                           self.gap_periods, self.safe_state_requests, self.error_frames],
                          dtype=np.int64)

    @classmethod
    def from_array(cls, values: np.ndarray[Any, Any]) -> LinkCounters:
        """Inverse of :meth:`as_array` (an array of before ``error_frames``: 0 of them)."""
        v = [int(x) for x in values] + [0] * (11 - len(values))
        (lost, dup, ooo, corrupt, unknown, sync, resyncs, gaps, gap_periods,
         safe, errors) = v[:11]
        return cls(lost=lost, duplicate=dup, out_of_order=ooo, corrupt=corrupt,
                   unknown_id=unknown, sync=sync, resyncs=resyncs, gaps=gaps,
                   gap_periods=gap_periods, safe_state_requests=safe, error_frames=errors)


@dataclass(slots=True)
class PlantTiming:
    """Wall-clock record of the plant's loop (s on its monotonic clock, µs where named).

    ``tick`` holds when each control period started, ``late_us`` how late that was
    against its absolute deadline (real time; 0 in lockstep), ``latency_us`` the
    measurement -> command time of every command by its echoed counter,
    ``deadline_misses`` the ticks whose command had not arrived.
    """

    tick: list[float] = field(default_factory=list)
    late_us: list[float] = field(default_factory=list)
    latency_us: list[float] = field(default_factory=list)
    deadline_misses: int = 0
    stale_commands: int = 0
    watchdog_tick: int = -1
    last_answered: int = -1
    dropped_on_purpose: int = 0
    busy_us: list[float] = field(default_factory=list)
    loop_cpu_s: float = 0.0
    """CPU time of the plant process over its loop (s): per-cycle cost benchmarks."""
    cycles: int = 0
    """Control periods run (kept also when the statistics are off)."""
    link: LinkCounters = field(default_factory=LinkCounters)
    loop_wall_s: float = 0.0
    """Wall time of the control loop alone (s): from the start of the first control step
    to the end of the last (no start-up, heartbeat wait or log writing)."""
    missed_ticks: list[int] = field(default_factory=list)
    """Real time: the ticks that had no fresh command (``[safety] missed_command`` applied)."""
    deadline_miss_ticks: list[int] = field(default_factory=list)
    """Real time: the ticks counted in ``deadline_misses`` (the previous measurement's
    command had not arrived)."""


def link_counters_of(stats: Any) -> LinkCounters:
    """The :class:`LinkCounters` of a receiver's statistics."""
    return LinkCounters(lost=stats.lost, duplicate=stats.duplicate,
                        out_of_order=stats.out_of_order, corrupt=stats.corrupt,
                        unknown_id=stats.unknown_id, sync=stats.sync, resyncs=stats.resyncs,
                        error_frames=stats.error_frames)


def counters_dict(counters: LinkCounters) -> dict[str, int]:
    """LinkCounters as JSON."""
    return asdict(counters)


def counters_from(data: object) -> LinkCounters:
    """LinkCounters from a status JSON object (zeros for what is missing)."""
    if not isinstance(data, dict):
        return LinkCounters()
    return LinkCounters(**{f.name: int(data.get(f.name, 0)) for f in fields(LinkCounters)})


@dataclass(slots=True)
class NodeTables:
    """What both nodes streamed into a bench run's ``nodes/`` folder, opened for reading.

    Works on whatever a node left: a killed node's tables end at its last flush (its
    status names the rows that flush completed).
    """

    work: Path
    rows: FileTable
    samples: FileTable
    record: FileTable
    plant_timing: PlantTiming
    firmware_link: LinkCounters
    leg_transitions: int
    plant_status: dict[str, Any]
    firmware_status: dict[str, Any]

    @classmethod
    def open(cls, work: Path) -> NodeTables:
        """Open the tables of ``work`` (missing files are empty tables)."""
        from hil.plant import layout as lay  # noqa: PLC0415  (records stay import-light)

        plant = read_status(work / PLANT_STATUS)
        firmware = read_status(work / FIRMWARE_STATUS)
        rows = FileTable(work / PLANT_ROWS, lay.ROW_WIDTH, rows=int(plant.get("steps", 0)))
        timing = PlantTiming(
            deadline_misses=int(plant.get("deadline_misses", 0)),
            stale_commands=int(plant.get("stale_commands", 0)),
            watchdog_tick=int(plant.get("watchdog_tick", -1)),
            last_answered=int(plant.get("last_answered", -1)),
            dropped_on_purpose=int(plant.get("dropped_on_purpose", 0)),
            loop_cpu_s=float(plant.get("loop_cpu_s", 0.0)),
            loop_wall_s=float(plant.get("loop_wall_s", 0.0)),
            cycles=int(plant.get("cycles", 0)),
            link=counters_from(plant.get("link")),
            missed_ticks=[int(k) for k in plant.get("missed_ticks", [])],
            deadline_miss_ticks=[int(k) for k in plant.get("deadline_miss_ticks", [])])
        return cls(work=work, rows=rows,
                   samples=FileTable(work / PLANT_SAMPLES, lay.SAMPLE_WIDTH),
                   record=FileTable(work / FIRMWARE_RECORD, len(RECORD_COLUMNS)),
                   plant_timing=timing, firmware_link=counters_from(firmware.get("link")),
                   leg_transitions=int(plant.get("leg_transitions", 0)),
                   plant_status=plant, firmware_status=firmware)

    def timing_column(self, name: str) -> Callable[[], Iterator[NDArray[np.float64]]]:
        """One timing sample column, block by block: the plant's ``tick``/``late_us``/
        ``busy_us``/``latency_us`` or the firmware's ``step_ns`` (for the timing report)."""
        if name == "step_ns":
            return column_blocks(self.record, len(RECORD_COLUMNS) - 1)
        return column_blocks(FileTable(self.work / f"plant_{name}.f64", 1), 0)


class TableColumns:
    """Named columns of a table, each read (block by block) the first time it is asked for:
    ``TableColumns(rows, ROW_FIELDS).latch`` is the trace's latch column as an array."""

    def __init__(self, table: Table, fields: tuple[str, ...]) -> None:
        self._table = table
        self._fields = fields
        self._cache: dict[str, NDArray[np.float64]] = {}

    def __getattr__(self, name: str) -> NDArray[np.float64]:
        if name.startswith("_"):
            raise AttributeError(name)
        try:
            index = self._fields.index(name)
        except ValueError:
            raise AttributeError(name) from None
        if name not in self._cache:
            self._cache[name] = column(self._table, index)
        return self._cache[name]
