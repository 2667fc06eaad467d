"""Writing a run's files: metrics.json, trace.npz (docs/design/spec.md §5), samples.npz.

Each file goes through :mod:`hil.store.files` (atomic writes, JSON, streamed ``.npz``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from firmware_model.config import ControllerKind
from hil.plant.layout import ROW_FIELDS, SAMPLE_FIELDS
from hil.plant.pmsm import SampleLog
from hil.store.files import BLOCK_ROWS, write_json, write_npz_streamed
from hil.store.records import RECORD_COLUMNS, read_padded

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator
    from pathlib import Path

    from hil.config import BenchConfig
    from hil.plant.emulator import PlantLog
    from hil.store.records import FirmwareRecord, Table


def trace_arrays(
    config: BenchConfig, plant: PlantLog, firmware: FirmwareRecord
) -> dict[str, np.ndarray[Any, Any]]:
    """The ``trace.npz`` columns, one row per control step (docs/design/spec.md §5), of in-memory
    logs."""
    from hil.report.metrics import tables_of  # noqa: PLC0415  (metrics imports this module)

    rows, _samples, record = tables_of(plant, SampleLog(), firmware)
    return trace_of_tables(config, rows, record)


def trace_of_tables(config: BenchConfig, rows: Table, record: Table) -> dict[
        str, np.ndarray[Any, Any]]:
    """The ``trace.npz`` columns, one row per plant row, of the plant's rows and the
    firmware's record as tables (:meth:`hil.runtime.offline.MemorySink.tables`)."""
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
