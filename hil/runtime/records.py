"""Per-step records kept by the firmware side of a run (its own log, not telemetry)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.plant.emulator import PlantLog
from hil.plant.pmsm import SampleLog

if TYPE_CHECKING:
    from pathlib import Path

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

    def hold(self, periods: int) -> None:
        """Repeat the last entry for ``periods`` control periods without a measurement
        (lost on the link), with ``step_ns`` -1: one entry per control period stays."""
        if not self.theta_ref:
            return
        for name in _FIRMWARE_FIELDS:
            column: list[float] = getattr(self, name)
            column.extend([column[-1]] * periods)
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

    def __len__(self) -> int:
        return len(self.theta_ref)

    def pad_to(self, steps: int) -> None:
        """Fill steps the firmware never handled (lost measurements) up to ``steps`` rows.

        A padded row repeats the firmware's last log (what it last knew; NaN before its
        first step) with ``step_ns = -1``, so the trace keeps one row per control step and
        the compute-time statistics skip it.
        """
        while len(self.theta_ref) < steps:
            for name in _FIRMWARE_FIELDS:
                col: list[float] = getattr(self, name)
                col.append(col[-1] if col else float("nan"))
            self.step_ns.append(-1)


_FIRMWARE_FIELDS = ("theta_ref", "omega_ref", "theta_hat", "omega_hat", "t_load_hat", "cost")
_PLANT_FLOAT_FIELDS = ("t", "theta", "omega", "i_d", "i_q", "t_load", "i_a_meas", "i_b_meas",
                       "duty_a", "duty_b", "duty_c", "i_a", "i_b", "i_c", "u_dc")
_SAMPLE_FIELDS = ("t", "i_d", "i_q", "omega", "theta", "t_load")


def save_firmware_record(path: Path, record: FirmwareRecord) -> None:
    """Write a firmware record to ``path`` (.npz, exact float64/int64 columns)."""
    arrays = {name: np.asarray(getattr(record, name), dtype=np.float64)
              for name in _FIRMWARE_FIELDS}
    arrays["step_ns"] = np.asarray(record.step_ns, dtype=np.int64)
    arrays["profile"] = np.asarray(record.profile, dtype=np.float64).reshape(-1, 4)
    arrays["drive_json"] = np.asarray(json.dumps(record.drive))
    _save(path, arrays)


def load_firmware_record(path: Path) -> FirmwareRecord:
    """Read a record written by :func:`save_firmware_record`."""
    with np.load(path) as data:
        record = FirmwareRecord(**{name: data[name].tolist() for name in _FIRMWARE_FIELDS})
        record.step_ns = data["step_ns"].tolist()
        if "profile" in data.files:
            record.profile = [(float(a), float(b), float(c), float(d))
                              for a, b, c, d in data["profile"].tolist()]
        if "drive_json" in data.files:
            record.drive = json.loads(str(data["drive_json"]))
    return record


def save_plant_log(path: Path, log: PlantLog, samples: SampleLog) -> None:
    """Write the plant's per-step rows and its 5 µs samples to ``path`` (.npz)."""
    arrays = {f"row_{name}": np.asarray(getattr(log, name), dtype=np.float64)
              for name in _PLANT_FLOAT_FIELDS}
    arrays["row_encoder"] = np.asarray(log.encoder, dtype=np.int64)
    arrays["row_vector"] = np.asarray(log.vector, dtype=np.int64)
    arrays["row_latch"] = np.asarray(log.latch, dtype=np.int64)
    arrays["leg_transitions"] = np.asarray(log.leg_transitions, dtype=np.int64)
    for name in _SAMPLE_FIELDS:
        arrays[f"sample_{name}"] = np.asarray(getattr(samples, name), dtype=np.float64)
    _save(path, arrays)


def load_plant_log(path: Path) -> tuple[PlantLog, SampleLog]:
    """Read what :func:`save_plant_log` wrote."""
    with np.load(path) as data:
        log = PlantLog(**{name: data[f"row_{name}"].tolist() for name in _PLANT_FLOAT_FIELDS})
        log.encoder = data["row_encoder"].tolist()
        log.vector = data["row_vector"].tolist()
        log.latch = data["row_latch"].tolist()
        log.leg_transitions = int(data["leg_transitions"])
        samples = SampleLog()
        for name in _SAMPLE_FIELDS:
            setattr(samples, name, data[f"sample_{name}"].tolist())
    return log, samples


def _save(path: Path, arrays: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(path)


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

    def as_array(self) -> np.ndarray[Any, Any]:
        """The counters as an int64 array (for .npz)."""
        return np.asarray([self.lost, self.duplicate, self.out_of_order, self.corrupt,
                           self.unknown_id, self.sync, self.resyncs, self.gaps,
                           self.gap_periods, self.safe_state_requests], dtype=np.int64)

    @classmethod
    def from_array(cls, values: np.ndarray[Any, Any]) -> LinkCounters:
        """Inverse of :meth:`as_array`."""
        (lost, dup, ooo, corrupt, unknown, sync, resyncs, gaps, gap_periods,
         safe) = (int(v) for v in values)
        return cls(lost=lost, duplicate=dup, out_of_order=ooo, corrupt=corrupt,
                   unknown_id=unknown, sync=sync, resyncs=resyncs, gaps=gaps,
                   gap_periods=gap_periods, safe_state_requests=safe)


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


def save_plant_timing(path: Path, timing: PlantTiming) -> None:
    """Write the plant's timing record (.npz)."""
    _save(path, {
        "tick": np.asarray(timing.tick, dtype=np.float64),
        "late_us": np.asarray(timing.late_us, dtype=np.float64),
        "latency_us": np.asarray(timing.latency_us, dtype=np.float64),
        "busy_us": np.asarray(timing.busy_us, dtype=np.float64),
        "counters": np.asarray([timing.deadline_misses, timing.stale_commands,
                                timing.watchdog_tick, timing.dropped_on_purpose,
                                timing.last_answered, timing.cycles], dtype=np.int64),
        "link": timing.link.as_array(),
        "loop_cpu_s": np.asarray(timing.loop_cpu_s, dtype=np.float64),
        "loop_wall_s": np.asarray(timing.loop_wall_s, dtype=np.float64),
        "missed_ticks": np.asarray(timing.missed_ticks, dtype=np.int64),
    })


def load_plant_timing(path: Path) -> PlantTiming:
    """Read what :func:`save_plant_timing` wrote."""
    with np.load(path) as data:
        misses, stale, watchdog, dropped, answered, cycles = (
            int(v) for v in data["counters"])
        return PlantTiming(
            tick=data["tick"].tolist(), late_us=data["late_us"].tolist(),
            latency_us=data["latency_us"].tolist(), busy_us=data["busy_us"].tolist(),
            deadline_misses=misses, stale_commands=stale,
            watchdog_tick=watchdog, dropped_on_purpose=dropped, last_answered=answered,
            cycles=cycles,
            link=LinkCounters.from_array(data["link"]),
            loop_cpu_s=float(data["loop_cpu_s"]),
            loop_wall_s=float(data["loop_wall_s"]) if "loop_wall_s" in data.files else 0.0,
            missed_ticks=(data["missed_ticks"].tolist() if "missed_ticks" in data.files
                          else []))


def save_link_counters(path: Path, counters: LinkCounters, dropped_on_purpose: int = 0) -> None:
    """Write a node's receive counters (.npz)."""
    _save(path, {"link": counters.as_array(),
                 "dropped_on_purpose": np.asarray(dropped_on_purpose, dtype=np.int64)})


def load_link_counters(path: Path) -> tuple[LinkCounters, int]:
    """Read what :func:`save_link_counters` wrote."""
    with np.load(path) as data:
        return LinkCounters.from_array(data["link"]), int(data["dropped_on_purpose"])
