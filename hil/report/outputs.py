"""Writing a run's files: metrics.json, trace.npz (docs/design/spec.md §5), samples.npz,
manifest.json.

Every file is written atomically: into a hidden temporary file next to it, flushed,
then renamed over the target; a failure (disk full, size limit, interrupt) removes
the temporary file, so a run folder never holds half a file or a ``.tmp`` left behind.
A run folder is held by one run at a time (:class:`OutDirLock`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import errno
import fcntl
import json
import math
import os
import zipfile
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from firmware_model.config import ControllerKind
from hil.errors import ConfigError, DiskFullError
from hil.plant.layout import ROW_FIELDS, SAMPLE_FIELDS
from hil.plant.pmsm import SampleLog
from hil.runtime.records import RECORD_COLUMNS, read_padded

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator

    from hil.config import BenchConfig
    from hil.plant.emulator import PlantLog
    from hil.runtime.records import FirmwareRecord, Table

BLOCK_ROWS = 8192
"""Rows per block when streaming a table into an .npz."""


def prepare_out_dir(out: str | Path, option: str = "--out") -> Path:
    """Create the output directory if needed and check it is writable (ConfigError if not).

    Checked before a run starts, by creating and removing a probe file (permission
    bits alone do not tell: root ignores them, a read-only mount does not).
    """
    path = Path(out)
    if "\x00" in str(out):
        raise ConfigError(f"{option} {out!r}: a path cannot contain NUL bytes")
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{option} {path}: not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(
            f"{option} {path}: cannot create directory: {exc.strerror or exc}") from exc
    if not path.is_dir():
        raise ConfigError(f"{option} {path}: not a directory")
    probe = path / f".hil-probe-{os.getpid()}"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"{option} {path}: not writable: {exc.strerror or exc}") from exc
    return path


def check_output_file(path: Path | None, option: str) -> None:
    """Refuse, before a run, an output file whose folder is missing or not writable."""
    if path is None:
        return
    if "\x00" in str(path):
        raise ConfigError(f"{option} {path!r}: a path cannot contain NUL bytes")
    if path.is_dir():
        raise ConfigError(f"{option} {path}: is a directory, expected a file name")
    parent = path.parent if str(path.parent) else Path()
    if not parent.is_dir():
        raise ConfigError(f"{option} {path}: folder {parent} does not exist")
    prepare_out_dir(parent, option)


LOCK_NAME = ".hil.lock"


class OutDirLock:
    """One run per output folder: ``OUT/.hil.lock`` holds the owner's pid under ``flock``.

    The kernel releases the ``flock`` when its owner dies however it dies (kill -9
    included), so a lock file left behind is recognised as stale and taken over.
    """

    def __init__(self, out: Path) -> None:
        self.path = out / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> None:
        """Take the lock or raise ConfigError naming the running owner."""
        for _ in range(5):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
                    raise ConfigError(f"--out {self.path.parent}: cannot lock: {exc}") from exc
                owner = _read_pid(self.path)
                raise ConfigError(
                    f"--out {self.path.parent}: in use by another run (pid {owner}, lock "
                    f"{self.path}); wait for it or choose another --out") from None
            # the file may have been removed and re-created by its previous owner meanwhile
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            self._fd = fd
            return
        raise ConfigError(f"--out {self.path.parent}: could not take the lock {self.path}")

    def release(self) -> None:
        """Remove the lock file and release the lock (idempotent)."""
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            self.path.unlink()
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> OutDirLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _read_pid(path: Path) -> str:
    try:
        return path.read_text(encoding="ascii").strip() or "?"
    except (OSError, UnicodeDecodeError):
        return "?"


@contextlib.contextmanager
def atomic_file(path: Path) -> Iterator[IO[bytes]]:
    """Open a hidden temporary file next to ``path``; renamed over it when the block ends.

    On any failure the temporary file is removed and the target left as it was;
    ``ENOSPC``/``EFBIG``/``EDQUOT`` become :class:`DiskFullError` (exit code 3).
    """
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with tmp.open("wb") as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        tmp.replace(path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS:
            raise DiskFullError(f"cannot write {path}: {exc.strerror}") from exc
        raise


DISK_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EFBIG, errno.EDQUOT})
"""Errors that mean the disk (or the file-size limit) is full."""


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write JSON with NaN/inf as null, atomically (write then rename)."""
    text = json.dumps(_clean(data), indent=2) + "\n"
    with atomic_file(path) as handle:
        handle.write(text.encode("utf-8"))


def jsonable(value: Any) -> Any:
    """Dataclasses, enums, paths and tuples as plain JSON values (for manifest.json)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    return value


def trace_arrays(
    config: BenchConfig, plant: PlantLog, firmware: FirmwareRecord
) -> dict[str, np.ndarray[Any, Any]]:
    """The ``trace.npz`` columns, one row per control step (docs/design/spec.md §5), of in-memory
    logs."""
    from hil.report.metrics import tables_of  # noqa: PLC0415  (metrics imports this module)

    rows, _samples, record = tables_of(plant, SampleLog(), firmware)
    steps = rows.rows
    return {name: np.concatenate(list(blocks(steps))) if steps else
            np.empty(0, dtype=dtype)
            for name, dtype, blocks in _trace_columns(config, rows, record)}


def _trace_columns(config: BenchConfig, rows: Table, record: Table) -> list[
        tuple[str, Any, Callable[[int], Iterator[np.ndarray[Any, Any]]]]]:
    """(name, dtype, blocks(steps)) of every trace column, in docs/design/spec.md §5 order."""
    foc = config.firmware.kind is ControllerKind.FOC

    def source(table: Table, index: int, dtype: Any) -> Callable[
            [int], Iterator[np.ndarray[Any, Any]]]:
        def blocks(steps: int) -> Iterator[np.ndarray[Any, Any]]:
            for start in range(0, steps, BLOCK_ROWS):
                block = read_padded(table, start, min(steps, start + BLOCK_ROWS))[:, index]
                yield block.astype(dtype)
        return blocks

    def nan_column(steps: int) -> Iterator[np.ndarray[Any, Any]]:
        for start in range(0, steps, BLOCK_ROWS):
            yield np.full(min(steps, start + BLOCK_ROWS) - start, np.nan)

    row = {name: i for i, name in enumerate(ROW_FIELDS)}
    rec = {name: i for i, name in enumerate(RECORD_COLUMNS)}
    f64, i64 = np.float64, np.int64
    columns: list[tuple[str, Any, Callable[[int], Iterator[np.ndarray[Any, Any]]]]] = [
        (name, f64, source(rows, row[name], f64))
        for name in ("t", "theta", "omega", "i_d", "i_q", "t_load")]
    columns += [(name, f64, source(record, rec[name], f64))
                for name in ("theta_ref", "omega_ref")]
    columns += [(name, f64, source(rows, row[name], f64)) for name in ("i_a_meas", "i_b_meas")]
    columns += [(name, i64, source(rows, row[name], i64)) for name in ("encoder", "vector")]
    columns += [(name, f64, source(record, rec[name], f64))
                for name in ("omega_hat", "theta_hat")]
    columns.append(("t_load_hat", f64, nan_column if foc else source(record, rec["t_load_hat"],
                                                                       f64)))
    # the plant's protection and true phase currents (beyond docs/design/spec.md §5's columns)
    columns.append(("latch", i64, source(rows, row["latch"], i64)))
    columns += [(name, f64, source(rows, row[name], f64)) for name in ("i_a", "i_b", "i_c", "u_dc")]
    if foc:
        columns += [(name, f64, source(rows, row[name], f64))
                    for name in ("duty_a", "duty_b", "duty_c")]
    if foc and config.firmware.stimuli:  # the total signal at a current-loop injection point
        columns.append(("injection_total", f64, source(record, rec["cost"], f64)))
    return columns


def write_npz_streamed(path: Path, steps: int, columns: list[
        tuple[str, Any, Callable[[int], Iterator[np.ndarray[Any, Any]]]]]) -> None:
    """An ``.npz`` (deflated, what ``np.load`` reads) written column by column, block by
    block, atomically: memory stays bounded however many rows."""
    with atomic_file(path) as handle, zipfile.ZipFile(
            handle, mode="w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as archive:
        for name, dtype, blocks in columns:
            header = {"descr": np.lib.format.dtype_to_descr(np.dtype(dtype)),
                      "fortran_order": False, "shape": (steps,)}
            with archive.open(f"{name}.npy", mode="w", force_zip64=True) as member:
                np.lib.format.write_array_header_1_0(member, header)
                written = 0
                for block in blocks(steps):
                    member.write(np.ascontiguousarray(block, dtype=dtype).tobytes())
                    written += block.size
                if written != steps:
                    raise ValueError(f"{path}: column {name} has {written} rows, not {steps}")


def write_run_tables(  # noqa: PLR0917
    out: Path,
    config: BenchConfig,
    metrics: dict[str, Any],
    rows: Table,
    samples: Table,
    record: Table,
    *,
    drive: dict[str, Any] | None = None,
) -> None:
    """Write metrics.json, trace.npz and samples.npz from (streamed) tables into ``out``,
    and ``drive.json`` (the drive's transitions and moves) when the run has its report.

    ``trace.npz`` holds one row per step the plant completed (``metrics["steps"]``); the
    firmware's columns are NaN for steps it has no record of (it died first);
    ``samples.npz`` the 5 µs true states up to the last completed step.
    """
    steps = int(metrics["steps"])
    write_json(out / "metrics.json", metrics)
    if drive:
        write_json(out / "drive.json", drive)
    write_npz_streamed(out / "trace.npz", steps, _trace_columns(config, rows, record))
    duration = steps * config.control_period
    count = _samples_until(samples, duration)

    def sample_source(index: int) -> Callable[[int], Iterator[np.ndarray[Any, Any]]]:
        def blocks(n: int) -> Iterator[np.ndarray[Any, Any]]:
            for start in range(0, n, BLOCK_ROWS):
                yield samples.read(start, min(n, start + BLOCK_ROWS))[:, index]
        return blocks

    write_npz_streamed(out / "samples.npz", count,
                       [(name, np.float64, sample_source(i))
                        for i, name in enumerate(SAMPLE_FIELDS)])


def _samples_until(samples: Table, duration: float) -> int:
    """How many leading samples have ``t <= duration`` (samples are in time order)."""
    count = 0
    for start in range(0, samples.rows, BLOCK_ROWS):
        t = samples.read(start, min(samples.rows, start + BLOCK_ROWS))[:, 0]
        inside = int(np.searchsorted(t, duration + 1e-12, side="right"))
        count += inside
        if inside < t.size:
            break
    return count


def write_run(  # noqa: PLR0917
    out: Path,
    config: BenchConfig,
    metrics: dict[str, Any],
    plant: PlantLog,
    samples: SampleLog,
    firmware: FirmwareRecord,
) -> None:
    """Write metrics.json, trace.npz, samples.npz (5 µs true states) and drive.json (the
    drive's state transitions and the moves it executed) of in-memory logs."""
    from hil.report.metrics import tables_of  # noqa: PLC0415  (metrics imports this module)

    write_run_tables(out, config, metrics, *tables_of(plant, samples, firmware),
                     drive=firmware.drive)
