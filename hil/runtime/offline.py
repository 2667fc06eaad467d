"""The offline closed loop: plant emulator and firmware model called directly.

It is the twin of a lockstep bench run: the same :class:`PlantEmulator`, the same
firmware, the same integer measurements and commands, only without the bus. The
loop itself is a kernel (:func:`run_steps`, compiled when numba is available) that
calls the very step kernels the bus processes call once per frame
(:func:`~hil.plant.emulator.emulator_step`, :func:`~firmware_model.firmware.mpc_step`,
:func:`~firmware_model.foc.foc_step`), so both produce the same bits.

``loop_wall_s`` covers the loop alone: building the plant and firmware (and compiling
or loading the kernels, :attr:`RunResult.startup_s`) happens before it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from firmware_model import workspace as _w
from firmware_model.config import ControllerKind
from firmware_model.drive import Drive
from firmware_model.firmware import MpcFirmware, build_firmware, mpc_step
from firmware_model.foc import FocFirmware, foc_step
from firmware_model.jit import JIT, as_array, float_buffer, int_buffer, kernel, monotonic_ns
from hil.ending import EndReason, interrupt_reason
from hil.faults.physical import plant_schedule
from hil.link.codec import Codec
from hil.plant import layout as lay
from hil.plant.emulator import ENABLED, PlantEmulator, PlantLog, emulator_step
from hil.plant.pmsm import SampleLog
from hil.runtime.link_twin import run_twin
from hil.runtime.sequencer import deliver, drive_report, enable_steps, schedule
from hil.store.records import (
    FIRMWARE_RECORD,
    PLANT_ROWS,
    PLANT_SAMPLES,
    RECORD_COLUMNS,
    ArrayTable,
    FileTable,
    FirmwareRecord,
    TableWriter,
)

if TYPE_CHECKING:
    from pathlib import Path

    from numpy.typing import NDArray

    from firmware_model.firmware import Firmware
    from firmware_model.jit import FloatBuffer, IntBuffer
    from hil.config import BenchConfig
    from hil.plant.faults import PlantFaultSchedule
    from hil.runtime.progress import ProgressCallback


CHUNK_STEPS = 2000
"""Steps per call of the compiled loop (progress is reported between calls)."""

RECORD_WIDTH = 6
"""Firmware record row: theta_ref, omega_ref, theta_hat, omega_hat, t_load_hat, cost."""


@dataclass(frozen=True, slots=True)
class RunResult:
    """Everything a run produced: plant rows and samples, firmware record, wall times.

    ``loop_wall_s`` is the closed loop alone; ``startup_s`` building plant and
    firmware before it (including compiling or loading the kernels).
    """

    config: BenchConfig
    plant: PlantLog
    samples: SampleLog
    firmware: FirmwareRecord
    loop_wall_s: float
    startup_s: float = 0.0
    interrupted: bool = False
    """Ctrl-C stopped the loop; everything holds the steps completed before it."""
    steps_done: int = 0
    """Control steps completed."""
    ended_by: EndReason = EndReason.COMPLETED
    """How the loop ended (a signal or completion)."""
    link_faults: dict[str, Any] | None = None
    """With link faults: what each node's edge injected and detected (faults report)."""
    watchdog_step: int = -1
    """With link faults: the step the plant's watchdog latched at (-1: never)."""
    physical_faults: dict[int, dict[str, Any]] | None = None
    """With sensor / power-stage faults: when each acted (faults report)."""
    drive: dict[str, Any] = field(default_factory=dict)
    """The drive's report (``drive.json``: transitions, moves, late moves)."""
    profile: tuple[tuple[float, float, float, float], ...] = ()
    """The reference segments the firmware executed (tracking errors are against them)."""
    plant_intervals: dict[str, int] = field(default_factory=dict)
    """Intervals the plant advanced by each path (``metrics.json`` ``plant_intervals``)."""


def plant_faults(config: BenchConfig) -> PlantFaultSchedule:
    """The sensor, power-stage and mechanical faults of the config's schedule, for the plant
    (:mod:`hil.plant.faults`; noise faults seeded by the scenario seed and their index)."""
    return plant_schedule(config.faults, seed=config.scenario.seed)


def build_plant(config: BenchConfig, faults: PlantFaultSchedule | None = None) -> PlantEmulator:
    """The plant emulator of a config, with its noise generator seeded from the scenario
    and the physical ``faults`` (:mod:`hil.plant.faults`) it is to suffer."""
    return PlantEmulator(
        config.motor,
        config.inverter,
        config.sensors,
        config.scenario.load,
        control_period=config.control_period,
        pwm=config.firmware.kind is ControllerKind.FOC,
        actuation_delay_steps=config.timing.actuation_delay_steps,
        rng=np.random.default_rng(config.scenario.seed),
        safety=config.safety,
        faults=plant_faults(config) if faults is None else faults,
        dc_link=config.dc_link,
        integrator=config.integrator,
    )


@kernel
def run_steps(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, n: IntBuffer, samples: FloatBuffer, rows: FloatBuffer,
    ws: FloatBuffer, iw: IntBuffer, record: FloatBuffer, step_ns: IntBuffer,
    clock: IntBuffer, foc: bool, extra_ns: int, k0: int, k1: int,
) -> None:
    """Closed-loop steps ``k0..k1-1``: firmware step (timed), record, plant step.

    The firmware answers the plant's latest measurement (``n[MEAS:]``); its log row
    goes to ``record`` (``RECORD_WIDTH`` floats per step, from row 0 for step ``k0``)
    and its wall time, ns, to ``step_ns``. ``extra_ns`` is the firmware's emulated extra
    compute time (busy wait). Every measurement is answered: a run whose frames are lost
    (the fault schedule's drops) goes through the frame-level twin
    (:mod:`hil.runtime.link_twin`), whose plant applies the missed-command rule of
    :class:`~hil.runtime.link_twin.MissedPolicy`.
    """
    meas = lay.MEAS
    for k in range(k0, k1):
        code_a, code_b, enc = n[meas], n[meas + 1], n[meas + 2]
        vector, duty_a, duty_b, duty_c = 0, 0, 0, 0
        t0 = monotonic_ns(clock)
        if foc:
            duty_a, duty_b, duty_c = foc_step(ws, iw, code_a, code_b, enc, 1)
        else:
            vector = mpc_step(ws, iw, code_a, code_b, enc, 1)
        t1 = monotonic_ns(clock)
        if extra_ns > 0:
            while t1 - t0 < extra_ns:
                t1 = monotonic_ns(clock)
        step_ns[k - k0] = t1 - t0
        j = (k - k0) * RECORD_WIDTH
        record[j] = ws[_w.LOG]
        record[j + 1] = ws[_w.LOG + 1]
        record[j + 2] = ws[_w.LOG + 3]
        record[j + 3] = ws[_w.LOG + 4]
        record[j + 4] = ws[_w.LOG + 5]
        record[j + 5] = ws[_w.LOG + 8]
        emulator_step(f, n, samples, rows, vector, duty_a, duty_b, duty_c, ENABLED)


def _record_rows(record: FloatBuffer, step_ns: IntBuffer, steps: int) -> NDArray[np.float64]:
    """The chunk's firmware record as ``(steps, 7)`` rows (:data:`RECORD_COLUMNS`)."""
    table = np.empty((steps, len(RECORD_COLUMNS)))
    table[:, :RECORD_WIDTH] = as_array(record[: steps * RECORD_WIDTH]).reshape(steps, RECORD_WIDTH)
    table[:, RECORD_WIDTH] = as_array(step_ns[:steps], np.int64)
    return table


class RunSink(Protocol):
    """Where :func:`simulate` puts each chunk: plant rows, 5 µs samples, firmware rows."""

    def write_chunk(self, rows: NDArray[np.float64], samples: NDArray[np.float64],
                    record: NDArray[np.float64], leg_transitions: int) -> None:
        """Take one chunk (each a copy the sink may keep)."""


class MemorySink:
    """Keeps every chunk in memory; :meth:`result` joins them (library use, short runs)."""

    def __init__(self) -> None:
        self.rows: list[NDArray[np.float64]] = []
        self.samples: list[NDArray[np.float64]] = []
        self.record: list[NDArray[np.float64]] = []
        self.leg_transitions = 0

    def write_chunk(self, rows: NDArray[np.float64], samples: NDArray[np.float64],
                    record: NDArray[np.float64], leg_transitions: int) -> None:
        self.rows.append(rows)
        self.samples.append(samples)
        self.record.append(record)
        self.leg_transitions = leg_transitions

    def tables(self) -> tuple[ArrayTable, ArrayTable, ArrayTable]:
        """Plant rows, samples and firmware record as the tables the metrics and the trace
        read (:func:`~hil.report.metrics.table_metrics`): the chunks joined, no column
        copied out and back (what a campaign cell needs, :meth:`logs` is for the logs)."""
        return (ArrayTable(_joined(self.rows, lay.ROW_WIDTH)),
                ArrayTable(_joined(self.samples, lay.SAMPLE_WIDTH)),
                ArrayTable(_joined(self.record, len(RECORD_COLUMNS))))

    def logs(self) -> tuple[PlantLog, SampleLog, FirmwareRecord]:
        """Plant rows, samples and firmware record as the in-memory logs."""
        rows = _joined(self.rows, lay.ROW_WIDTH)
        samples = _joined(self.samples, lay.SAMPLE_WIDTH)
        record = _joined(self.record, len(RECORD_COLUMNS))
        cols: dict[str, Any] = {name: rows[:, i] for i, name in enumerate(lay.ROW_FIELDS)}
        cols["encoder"] = cols["encoder"].astype(np.int64)
        cols["vector"] = cols["vector"].astype(np.int64)
        cols["latch"] = cols["latch"].astype(np.int64)
        plant_log = PlantLog(**cols, leg_transitions=self.leg_transitions)
        sample_log = SampleLog()
        for i, name in enumerate(lay.SAMPLE_FIELDS):
            setattr(sample_log, name, samples[:, i])
        fw = FirmwareRecord(**{name: record[:, i].tolist()
                               for i, name in enumerate(RECORD_COLUMNS[:-1])})
        fw.step_ns = record[:, -1].astype(np.int64).tolist()
        return plant_log, sample_log, fw


def _joined(chunks: list[NDArray[np.float64]], width: int) -> NDArray[np.float64]:
    return np.concatenate(chunks) if chunks else np.empty((0, width))


def kernel_state(firmware: Firmware) -> tuple[FloatBuffer, IntBuffer, bool]:
    """The compiled step's workspace of ``firmware`` (floats, ints) and whether it is FOC."""
    if isinstance(firmware, MpcFirmware):
        ws, iw = firmware.kernel_state
        return ws, iw, False
    if isinstance(firmware, FocFirmware):
        ws, iw = firmware.kernel_state
        return ws, iw, True
    raise TypeError(f"no step kernel for {type(firmware).__name__}")


def simulate(config: BenchConfig, progress: ProgressCallback | None = None,
             sink: RunSink | None = None, *,
             faults: PlantFaultSchedule | None = None,
             codec: Codec | None = None) -> RunResult:
    """Run the scenario of ``config`` offline (with the physical ``faults``; default: those
    of the config's fault schedule) and return what it produced.

    The loop runs in chunks of :data:`CHUNK_STEPS`; after each the plant's rows and
    samples and the firmware's record go to ``sink`` and the buffers start over, so
    memory does not grow with the duration. Without a sink they are kept in memory
    and returned in the :class:`RunResult`; with one, the result's logs are empty.
    With link faults it runs the frame-level twin (:mod:`hil.runtime.link_twin`).

    The firmware runs behind its drive state machine (:class:`~firmware_model.drive.Drive`)
    and receives the scenario's moves and commands from the sequencer at the very steps
    a bus run sends them (:mod:`hil.runtime.sequencer`). Stretches in which the drive runs
    go through the compiled loop in chunks cut at every such event (and fault step);
    disabled steps are handled one by one (a chunk of one step each). ``codec`` is the
    caller's (its DBC's scales quantise the moves; default: built here).
    """
    if config.faults.link:
        return _simulate_link_faults(config, progress, sink, codec)
    t_build = time.perf_counter()
    plant = build_plant(config, faults)
    firmware = build_firmware(config.firmware)
    drive = Drive(firmware, quick_stop_alpha=config.firmware.quick_stop_alpha)
    items = schedule(config, codec if codec is not None else Codec())
    arms = enable_steps(items)
    na = 0
    steps = config.steps
    ws, iw, foc = kernel_state(firmware)
    chunk = CHUNK_STEPS  # also without a progress bar: Ctrl-C is seen between chunks
    record = float_buffer(chunk * RECORD_WIDTH)
    step_ns = int_buffer(chunk)
    clock = int_buffer(2)
    extra_ns = round(config.firmware.extra_compute_delay * 1e9)
    if JIT:  # compile (or load) the loop before timing it: zero steps
        buf = plant.buffers
        run_steps(buf.f, buf.n, buf.samples, buf.rows, float_buffer(ws), int_buffer(iw),
                  record, step_ns, clock, foc, extra_ns, 0, 0)
    startup = time.perf_counter() - t_build
    memory = MemorySink() if sink is None else None
    out: RunSink = memory if memory is not None else sink  # type: ignore[assignment]
    start = time.perf_counter()
    plant.start()
    k = 0
    nxt = 0
    reported = 0
    interrupted = False
    try:
        while k < steps:
            while nxt < len(items) and items[nxt].send_step <= k:
                deliver(drive, items[nxt].item)
                nxt += 1
            while na < len(arms) and arms[na] <= k:  # the bench enables the drive
                plant.arm_release()
                na += 1
            plant.apply_faults()  # the same buffer writes at the same steps as step() does
            if drive.prepare(plant.measurement):
                ends = [steps, k + chunk, max(k + 1, plant.next_fault_step())]
                if nxt < len(items):
                    ends.append(items[nxt].send_step)
                if na < len(arms):
                    ends.append(arms[na])
                event = drive.next_event()
                if event is not None:
                    ends.append(event)
                k1 = int(max(k + 1, min(ends)))
                plant.reserve(k1 - k)
                buf = plant.buffers
                run_steps(buf.f, buf.n, buf.samples, buf.rows, ws, iw, record, step_ns, clock,
                          foc, extra_ns, k, k1)
                plant.advanced(k1 - k)
            else:
                t0 = time.perf_counter_ns()
                command = drive.idle(plant.measurement)
                step_ns[0] = time.perf_counter_ns() - t0
                _record_log(record, 0, firmware)
                plant.step(command)
                k1 = k + 1
            rows, samples = plant.drain()
            out.write_chunk(rows, samples, _record_rows(record, step_ns, k1 - k),
                            plant.leg_transitions)
            k = k1
            if progress is not None and k - reported >= chunk:
                reported = k
                progress(k, steps)
    except KeyboardInterrupt as exc:  # keep what is complete: the chunks before the interrupt
        interrupted = True
        reason = interrupt_reason(exc)
    else:
        reason = EndReason.COMPLETED
    wall = time.perf_counter() - start
    if memory is not None:
        plant_log, samples_log, fw_record = memory.logs()
    else:
        plant_log, samples_log, fw_record = PlantLog(), SampleLog(), FirmwareRecord()
    if progress is not None and not interrupted:
        progress(steps, steps)
    fw_record.profile = drive.executed_profile
    fw_record.drive = drive_report(drive)
    return RunResult(config=config, plant=plant_log, samples=samples_log, firmware=fw_record,
                     loop_wall_s=wall, startup_s=startup, interrupted=interrupted,
                     steps_done=k, ended_by=reason, drive=fw_record.drive,
                     profile=tuple(fw_record.profile), plant_intervals=plant.intervals)


def _record_log(record: FloatBuffer, k: int, firmware: Firmware) -> None:
    """The firmware record row of step ``k`` from the firmware's log (as run_steps does)."""
    log = firmware.log
    j = k * RECORD_WIDTH
    record[j] = log.theta_ref
    record[j + 1] = log.omega_ref
    record[j + 2] = log.theta_hat
    record[j + 3] = log.omega_hat
    record[j + 4] = log.t_load_hat
    record[j + 5] = log.cost


class FileSink:
    """Streams each chunk of :func:`simulate` to tables in ``folder`` (memory stays flat).

    The same tables as a bench's nodes write (``plant_rows.f64``, ``plant_samples.f64``,
    ``firmware_record.f64``), read back as :class:`~hil.store.records.FileTable`.
    """

    def __init__(self, folder: Path) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        self.folder = folder
        self._rows = TableWriter(folder / PLANT_ROWS, lay.ROW_WIDTH)
        self._samples = TableWriter(folder / PLANT_SAMPLES, lay.SAMPLE_WIDTH)
        self._record = TableWriter(folder / FIRMWARE_RECORD, len(RECORD_COLUMNS))
        self.leg_transitions = 0

    def write_chunk(self, rows: NDArray[np.float64], samples: NDArray[np.float64],
                    record: NDArray[np.float64], leg_transitions: int) -> None:
        self._samples.append(samples)
        self._record.append(record)
        self._rows.append(rows)
        self.leg_transitions = leg_transitions

    def close(self) -> None:
        """Close the tables."""
        for writer in (self._rows, self._samples, self._record):
            writer.close()

    def tables(self) -> tuple[FileTable, FileTable, FileTable]:
        """(rows, samples, record) for reading."""
        return (FileTable(self.folder / PLANT_ROWS, lay.ROW_WIDTH),
                FileTable(self.folder / PLANT_SAMPLES, lay.SAMPLE_WIDTH),
                FileTable(self.folder / FIRMWARE_RECORD, len(RECORD_COLUMNS)))


def _simulate_link_faults(config: BenchConfig, progress: ProgressCallback | None,
                          sink: RunSink | None, codec: Codec | None = None) -> RunResult:
    """The twin of a lockstep run with link faults: frames through both nodes' edges.

    It keeps the run in memory (link-fault runs are test-length); with a ``sink`` the
    whole run goes to it as one chunk at the end, steps completed before a Ctrl-C included.
    """
    t_build = time.perf_counter()
    plant = build_plant(config)
    steps = config.steps
    startup = time.perf_counter() - t_build
    start = time.perf_counter()
    plant.start()
    plant.reserve(steps)
    record, twin, interrupted = run_twin(config, plant, steps, progress, codec=codec)
    wall = time.perf_counter() - start
    if progress is not None and not interrupted:
        progress(steps, steps)
    done = len(record)
    faults_json = twin.faults_json(config.control_period)
    if sink is not None:
        rows, samples = plant.drain()
        sink.write_chunk(rows, samples, record.take_rows(), plant.leg_transitions)
        plant_log, samples_log, fw_record = PlantLog(), SampleLog(), FirmwareRecord()
    else:
        plant_log, samples_log, fw_record = plant.log, plant.plant.samples, record
    return RunResult(config=config, plant=plant_log, samples=samples_log, firmware=fw_record,
                     loop_wall_s=wall, startup_s=startup, interrupted=interrupted,
                     steps_done=done, ended_by=twin.ended_by, link_faults=faults_json,
                     drive=record.drive, profile=tuple(record.profile),
                     watchdog_step=twin.watchdog_step, physical_faults=twin.physical,
                     plant_intervals=plant.intervals)
