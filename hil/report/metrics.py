"""Tracking and quality metrics of a run (docs/design/spec.md §5, keys frozen).

Everything but the timing figures is computed from the true plant states sampled
every 5 µs, against the exact reference the firmware executed (the profile of the moves it
received, from its own log) at those instants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from firmware_model.config import ControllerKind
from firmware_model.jit import float_buffer
from firmware_model.ramp import RampGenerator
from hil.plant.layout import ROW_FIELDS, SAMPLE_FIELDS
from hil.store.records import RECORD_COLUMNS, ArrayTable, column_blocks, read_padded
from hil.timing.stats import extent, mapped, percentiles

if TYPE_CHECKING:
    from collections.abc import Iterator, Mapping, Sequence

    from numpy.typing import NDArray

    from hil.config import BenchConfig
    from hil.plant.emulator import PlantLog
    from hil.plant.pmsm import SampleLog
    from hil.store.records import FirmwareRecord, Table


@dataclass(frozen=True, slots=True, kw_only=True)
class MetricWindows:
    """Time windows (s) of the window-based metrics; docs/design/spec.md §5 defaults."""

    ripple: tuple[float, float] = (0.10, 0.15)
    ripple_mean_width: float = 0.5e-3
    load_estimate: tuple[tuple[float, float], ...] = ((0.17, 0.20), (0.32, 0.35))


def reference_at(config: BenchConfig, t: NDArray[np.float64],
                 firmware: FirmwareRecord | None = None) -> tuple[
        NDArray[np.float64], NDArray[np.float64]]:
    """Exact position and speed references (rad, rad/s) at the instants ``t``.

    The reference the firmware executed (its log's profile of the moves it received)
    when the record has one; else the config's moves.
    """
    if firmware is not None and firmware.profile:
        return ExecutedProfile(firmware.profile).references(t)
    return RampGenerator(config.firmware.moves).references(t)


class ExecutedProfile(RampGenerator):
    """A :class:`RampGenerator` over given segments (the firmware's executed profile)."""

    def __init__(self, segments: list[tuple[float, float, float, float]]) -> None:
        super().__init__(())
        self._segments = tuple(segments)
        self._flat = float_buffer(v for seg in self._segments for v in seg)


def _moving_mean(x: NDArray[np.float64], width: int) -> NDArray[np.float64]:
    """Centred moving mean over ``width`` samples (odd), shrinking at the ends."""
    half = width // 2
    c = np.concatenate(([0.0], np.cumsum(x)))
    idx = np.arange(x.size)
    lo = np.maximum(idx - half, 0)
    hi = np.minimum(idx + half + 1, x.size)
    result: NDArray[np.float64] = (c[hi] - c[lo]) / (hi - lo)
    return result


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


BLOCK_ROWS = 8192
"""Rows per block when metrics stream over a table: blocks start at multiples of this
row index whatever the table is (on disk or in memory), so both give the same bits."""


def compute_metrics(
    config: BenchConfig,
    plant: PlantLog,
    samples: SampleLog,
    firmware: FirmwareRecord,
    loop_wall_s: float,
    *,
    windows: MetricWindows | None = None,
    plant_intervals: Mapping[str, int] | None = None,
) -> dict[str, Any]:
    """The ``metrics.json`` dictionary of a run held in memory (see :func:`table_metrics`)."""
    tables = tables_of(plant, samples, firmware)
    return table_metrics(config, *tables, plant.leg_transitions, loop_wall_s, windows=windows,
                         profile=firmware.profile, plant_intervals=plant_intervals)


def tables_of(plant: PlantLog, samples: SampleLog, firmware: FirmwareRecord) -> tuple[
        ArrayTable, ArrayTable, ArrayTable]:
    """In-memory logs as the (rows, samples, record) tables the streaming code reads."""
    rows = (np.column_stack([np.asarray(getattr(plant, name), dtype=np.float64)
                             for name in ROW_FIELDS]) if len(plant.t)
            else np.empty((0, len(ROW_FIELDS))))
    sample_cols = [np.asarray(getattr(samples, name), dtype=np.float64)
                   for name in SAMPLE_FIELDS]
    sample_table = (np.column_stack(sample_cols) if sample_cols[0].size
                    else np.empty((0, len(SAMPLE_FIELDS))))
    record = np.column_stack([np.asarray(getattr(firmware, name), dtype=np.float64)
                              for name in RECORD_COLUMNS]) if len(firmware) else np.empty(
        (0, len(RECORD_COLUMNS)))
    return ArrayTable(rows), ArrayTable(sample_table), ArrayTable(record)


def _blocks(table: Table, stop: int) -> Iterator[NDArray[np.float64]]:
    for start in range(0, min(stop, table.rows), BLOCK_ROWS):
        yield table.read(start, min(stop, start + BLOCK_ROWS))


def table_metrics(  # noqa: PLR0917
    config: BenchConfig,
    rows: Table,
    samples: Table,
    record: Table,
    leg_transitions: int,
    loop_wall_s: float,
    *,
    windows: MetricWindows | None = None,
    profile: Sequence[tuple[float, float, float, float]] = (),
    plant_intervals: Mapping[str, int] | None = None,
) -> dict[str, Any]:
    """The ``metrics.json`` dictionary (docs/design/spec.md §5 keys; NaN becomes null), streamed.

    ``plant_intervals`` (``{"closed_form": n, "integrator": n}``: the constant-voltage
    intervals the plant advanced by its interval solution and by RK4, see
    ``hil.plant.interval``) is added as that key when given.

    Tracking errors are against ``profile``, the reference segments the firmware executed
    (its drive's moves, :attr:`Drive.executed_profile`), when given; else the config's
    moves (the same for a drive enabled at 0 and never disabled: the paper runs).

    ``rows`` are the plant's per-step rows (``hil.plant.layout.ROW_FIELDS``), ``samples``
    its 5 µs true states (``SAMPLE_FIELDS``), ``record`` the firmware's per-step record
    (``RECORD_COLUMNS``). Memory is bounded by :data:`BLOCK_ROWS`, the ripple window and
    one column of step times; the result does not depend on how the tables are stored.
    A run of zero steps gives null figures.
    """
    w = windows or MetricWindows()
    # the steps the plant ran; a firmware that stopped earlier (killed, or the run
    # interrupted between its step and the plant's) has no entries for the last ones
    steps = rows.rows
    period = config.control_period
    duration = steps * period
    refs = (ExecutedProfile([(a, b, c, d) for a, b, c, d in profile]) if profile
            else RampGenerator(config.firmware.moves))
    n = 0
    sq_theta = sq_omega = sq_id = 0.0
    max_theta = max_omega = peak = -math.inf
    margin = 2.0 * w.ripple_mean_width
    ripple_t: list[NDArray[np.float64]] = []
    ripple_iq: list[NDArray[np.float64]] = []
    for whole in _blocks(samples, samples.rows):
        block = whole[whole[:, 0] <= duration + 1e-12]
        if block.shape[0] == 0:
            continue
        t = block[:, 0]
        theta_ref, omega_ref = refs.references(t)
        e_theta = theta_ref - block[:, 4]
        e_omega = omega_ref - block[:, 3]
        n += t.size
        sq_theta += float(np.sum(e_theta**2))
        sq_omega += float(np.sum(e_omega**2))
        sq_id += float(np.sum(block[:, 1] ** 2))
        max_theta = max(max_theta, float(np.max(np.abs(e_theta))))
        max_omega = max(max_omega, float(np.max(np.abs(e_omega))))
        peak = max(peak, float(np.max(np.hypot(block[:, 1], block[:, 2]))))
        near = (t >= w.ripple[0] - margin) & (t <= w.ripple[1] + margin)
        if np.any(near):
            ripple_t.append(t[near])
            ripple_iq.append(block[near, 2])

    ripple = math.nan
    if ripple_t:
        t = np.concatenate(ripple_t)
        i_q = np.concatenate(ripple_iq)
        dt = float(np.median(np.diff(t))) if t.size > 1 else period
        width = max(1, round(w.ripple_mean_width / dt)) | 1
        in_ripple = (t >= w.ripple[0]) & (t <= w.ripple[1])
        if np.count_nonzero(in_ripple) > 1:
            ripple = float(np.std((i_q - _moving_mean(i_q, width))[in_ripple]))

    load_err = math.nan
    if config.firmware.kind is not ControllerKind.FOC:
        sums = [0.0] * len(w.load_estimate)
        counts = [0] * len(w.load_estimate)
        for start in range(0, steps, BLOCK_ROWS):
            stop = min(steps, start + BLOCK_ROWS)
            tk = rows.read(start, stop)
            true = tk[:, 5]
            hat = read_padded(record, start, stop)[:, 4]
            for i, (lo, hi) in enumerate(w.load_estimate):
                sel = (tk[:, 0] >= lo) & (tk[:, 0] <= hi) & np.isfinite(hat)
                if np.any(sel):
                    sums[i] += float(np.sum(hat[sel] - true[sel]))
                    counts[i] += int(np.count_nonzero(sel))
        errors = [abs(total / count) for total, count in zip(sums, counts, strict=True)
                  if count]
        if errors:
            load_err = max(errors)

    # read block by block (memory flat in the run length); -1: a period without a
    # measurement (lost)
    step_ns = mapped(column_blocks(record, len(RECORD_COLUMNS) - 1, min(steps, record.rows)),
                     lambda ns: ns[ns >= 0])
    counted = extent(step_ns)
    median_us = percentiles(step_ns, [50], known=counted)[0] / 1e3 if counted[0] else None
    return {
        "controller": config.firmware.kind.value,
        "sim_time_s": duration,
        "steps": steps,
        "position_error_rms_rad": math.sqrt(sq_theta / n) if n else None,
        "position_error_max_rad": max_theta if n else None,
        "speed_error_rms_rad_s": math.sqrt(sq_omega / n) if n else None,
        "speed_error_max_rad_s": max_omega if n else None,
        "iq_ripple_a": _finite_or_none(ripple),
        "id_rms_a": math.sqrt(sq_id / n) if n else None,
        "current_peak_a": peak if n else None,
        "switching_frequency_hz": leg_transitions / (6.0 * duration) if steps else None,
        "load_torque_estimate_error_nm": _finite_or_none(load_err),
        "firmware_step_median_us": median_us,
        "loop_wall_s": loop_wall_s,
    } | ({} if plant_intervals is None else {"plant_intervals": {
        "closed_form": int(plant_intervals.get("closed_form", 0)),
        "integrator": int(plant_intervals.get("integrator", 0))}})


@dataclass(frozen=True, slots=True)
class LoadStepSettling:
    """How the load estimate followed one load step.

    ``settle_s`` is the time from the step until the estimate's trailing moving mean
    (``mean_width`` s) enters ``+-band`` times the step around the new load and stays
    there for ``hold`` s (None: never within the run).
    """

    t_step: float
    step: float
    settle_s: float | None
    mean_width: float = 0.5e-3
    band: float = 0.05
    hold: float = 10e-3


def load_step_settling(
    t: NDArray[np.float64], t_load_hat: NDArray[np.float64], t_load: NDArray[np.float64],
    *, mean_width: float = 0.5e-3, band: float = 0.05, hold: float = 10e-3,
) -> list[LoadStepSettling]:
    """Settling of the load estimate after every step of the true load (per control step).

    ``t`` (s) with a constant step; ``t_load_hat`` the firmware's estimate and ``t_load``
    the true load (N*m) at those instants. The window of each step ends at the next step
    (or the end of the run), so the estimate must stay ``hold`` s inside the band
    before anything else happens.
    """
    t = np.asarray(t, dtype=np.float64)
    est = np.asarray(t_load_hat, dtype=np.float64)
    true = np.asarray(t_load, dtype=np.float64)
    if t.size < 2:
        return []
    dt = float(t[1] - t[0])
    width = max(1, round(mean_width / dt))
    c = np.concatenate(([0.0], np.cumsum(est)))
    mean = np.full(est.size, np.nan)
    mean[width - 1:] = (c[width:] - c[:-width]) / width  # trailing: only the past
    stay = max(1, round(hold / dt))
    steps = np.nonzero(np.diff(true))[0] + 1
    bounds = [*steps.tolist(), true.size]
    out = []
    for i, k in enumerate(steps.tolist()):
        step = float(true[k] - true[k - 1])
        inside = np.abs(mean - true[k]) <= band * abs(step)
        end = bounds[i + 1]
        settle = None
        # first j in [k, end - stay] from which the next `stay` samples are all inside
        ok = inside[k:end].astype(np.int64)
        if ok.size >= stay:
            run = np.convolve(ok, np.ones(stay, dtype=np.int64), mode="valid")
            hits = np.nonzero(run == stay)[0]
            if hits.size:
                settle = float(t[k + hits[0]] - t[k])
        out.append(LoadStepSettling(t_step=float(t[k]), step=step, settle_s=settle,
                                    mean_width=mean_width, band=band, hold=hold))
    return out


def run_load_settling(plant: PlantLog, firmware: FirmwareRecord) -> list[LoadStepSettling]:
    """:func:`load_step_settling` of a run held in memory (default window, band and hold):
    the plant log's instants and true load against the firmware record's estimate."""
    return load_step_settling(np.asarray(plant.t), np.asarray(firmware.t_load_hat),
                              np.asarray(plant.t_load))


def speed_dip(t: NDArray[np.float64], omega_ref: NDArray[np.float64],
              omega: NDArray[np.float64], window: tuple[float, float]) -> float:
    """Largest ``omega_ref - omega`` (rad/s) inside ``window`` (s): the dip after a load step."""
    t = np.asarray(t, dtype=np.float64)
    sel = (t >= window[0]) & (t <= window[1])
    return float(np.max(np.asarray(omega_ref)[sel] - np.asarray(omega)[sel]))
