"""Per-step records kept by the firmware side of a run (its own log, not telemetry)."""

from __future__ import annotations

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


_FIRMWARE_FIELDS = ("theta_ref", "omega_ref", "theta_hat", "omega_hat", "t_load_hat", "cost")
_PLANT_FLOAT_FIELDS = ("t", "theta", "omega", "i_d", "i_q", "t_load", "i_a_meas", "i_b_meas",
                       "duty_a", "duty_b", "duty_c")
_SAMPLE_FIELDS = ("t", "i_d", "i_q", "omega", "theta", "t_load")


def save_firmware_record(path: Path, record: FirmwareRecord) -> None:
    """Write a firmware record to ``path`` (.npz, exact float64/int64 columns)."""
    arrays = {name: np.asarray(getattr(record, name), dtype=np.float64)
              for name in _FIRMWARE_FIELDS}
    arrays["step_ns"] = np.asarray(record.step_ns, dtype=np.int64)
    _save(path, arrays)


def load_firmware_record(path: Path) -> FirmwareRecord:
    """Read a record written by :func:`save_firmware_record`."""
    with np.load(path) as data:
        record = FirmwareRecord(**{name: data[name].tolist() for name in _FIRMWARE_FIELDS})
        record.step_ns = data["step_ns"].tolist()
    return record


def save_plant_log(path: Path, log: PlantLog, samples: SampleLog) -> None:
    """Write the plant's per-step rows and its 5 µs samples to ``path`` (.npz)."""
    arrays = {f"row_{name}": np.asarray(getattr(log, name), dtype=np.float64)
              for name in _PLANT_FLOAT_FIELDS}
    arrays["row_encoder"] = np.asarray(log.encoder, dtype=np.int64)
    arrays["row_vector"] = np.asarray(log.vector, dtype=np.int64)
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
        log.leg_transitions = int(data["leg_transitions"])
        samples = SampleLog()
        for name in _SAMPLE_FIELDS:
            setattr(samples, name, data[f"sample_{name}"].tolist())
    return log, samples


def _save(path: Path, arrays: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(path)
