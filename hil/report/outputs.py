"""Writing a run's files: metrics.json, trace.npz (SPEC §5) and samples.npz."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from firmware_model.config import ControllerKind
from hil.errors import ConfigError

if TYPE_CHECKING:
    from hil.config import BenchConfig
    from hil.plant.emulator import PlantLog
    from hil.plant.pmsm import SampleLog
    from hil.runtime.records import FirmwareRecord


def prepare_out_dir(out: str | Path) -> Path:
    """Create the output directory if needed (clear error if it cannot be)."""
    path = Path(out)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {path}: cannot create directory: {exc.strerror or exc}") from exc
    if not path.is_dir():
        raise ConfigError(f"--out {path}: not a directory")
    return path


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
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(_clean(data), indent=2) + "\n", encoding="utf-8")
    tmp.replace(path)


def trace_arrays(
    config: BenchConfig, plant: PlantLog, firmware: FirmwareRecord
) -> dict[str, np.ndarray[Any, Any]]:
    """The ``trace.npz`` columns, one row per control step (SPEC §5)."""
    n = min(len(plant.t), len(firmware))
    f64 = np.float64
    arrays: dict[str, np.ndarray[Any, Any]] = {
        "t": np.asarray(plant.t[:n], dtype=f64),
        "theta": np.asarray(plant.theta[:n], dtype=f64),
        "omega": np.asarray(plant.omega[:n], dtype=f64),
        "i_d": np.asarray(plant.i_d[:n], dtype=f64),
        "i_q": np.asarray(plant.i_q[:n], dtype=f64),
        "t_load": np.asarray(plant.t_load[:n], dtype=f64),
        "theta_ref": np.asarray(firmware.theta_ref[:n], dtype=f64),
        "omega_ref": np.asarray(firmware.omega_ref[:n], dtype=f64),
        "i_a_meas": np.asarray(plant.i_a_meas[:n], dtype=f64),
        "i_b_meas": np.asarray(plant.i_b_meas[:n], dtype=f64),
        "encoder": np.asarray(plant.encoder[:n], dtype=np.int64),
        "vector": np.asarray(plant.vector[:n], dtype=np.int64),
        "omega_hat": np.asarray(firmware.omega_hat[:n], dtype=f64),
        "theta_hat": np.asarray(firmware.theta_hat[:n], dtype=f64),
        "t_load_hat": np.asarray(firmware.t_load_hat[:n], dtype=f64),
        # the plant's protection and true phase currents (beyond SPEC §5's columns)
        "latch": np.asarray(plant.latch[:n], dtype=np.int64),
        "i_a": np.asarray(plant.i_a[:n], dtype=f64),
        "i_b": np.asarray(plant.i_b[:n], dtype=f64),
        "i_c": np.asarray(plant.i_c[:n], dtype=f64),
        "u_dc": np.asarray(plant.u_dc[:n], dtype=f64),
    }
    if config.firmware.kind is ControllerKind.FOC:
        arrays["duty_a"] = np.asarray(plant.duty_a[:n], dtype=f64)
        arrays["duty_b"] = np.asarray(plant.duty_b[:n], dtype=f64)
        arrays["duty_c"] = np.asarray(plant.duty_c[:n], dtype=f64)
        arrays["t_load_hat"] = np.full(n, np.nan)
    return arrays


def write_run(  # noqa: PLR0917
    out: Path,
    config: BenchConfig,
    metrics: dict[str, Any],
    plant: PlantLog,
    samples: SampleLog,
    firmware: FirmwareRecord,
) -> None:
    """Write metrics.json, trace.npz, samples.npz (5 µs true states) and drive.json (the
    drive's state transitions and the moves it executed) into ``out``."""
    write_json(out / "metrics.json", metrics)
    if firmware.drive:
        write_json(out / "drive.json", firmware.drive)
    np.savez_compressed(out / "trace.npz", allow_pickle=False,
                        **trace_arrays(config, plant, firmware))
    np.savez_compressed(
        out / "samples.npz",
        t=np.asarray(samples.t), i_d=np.asarray(samples.i_d), i_q=np.asarray(samples.i_q),
        omega=np.asarray(samples.omega), theta=np.asarray(samples.theta),
        t_load=np.asarray(samples.t_load),
    )
