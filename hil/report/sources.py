"""What a report is drawn from: a run directory or a bus recording, as one :class:`RunData`.

* A **run directory** (``hil simulate`` / ``hil bench`` output): ``trace.npz`` (one row
  per control step), ``metrics.json``, and when present ``timing.json``, ``shadow.json``
  and ``manifest.json``.
* A **recording** (``hil bench --log``, any python-can log format): decoded with the DBC.
  True states and the firmware's references and estimates come from the 1 kHz truth and
  telemetry frames, the vectors from every ``GateCommand``; time is the measurement count
  times T_s, and T_s is read off the recording itself: telemetry goes out every
  ``1 ms / T_s`` measurements (:data:`~hil.runtime.firmware_node.TELEMETRY_PERIOD`).
  Latency is measurement -> command by the echoed counter, on the recording's clock.

Units: s, rad, rad/s, A, N*m; latency in µs.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from firmware_model.signals import GateCommand, Measurement, PwmCommand
from hil.errors import ConfigError
from hil.link.codec import Codec
from hil.link.frames import (
    Fault,
    Heartbeat,
    TelemetryPosition,
    TelemetrySpeed,
    TelemetryStep,
    TruthCurrent,
    TruthPosition,
)
from hil.link.receiver import FrameReceiver
from hil.report.response_section import first_run_dir, load_response
from hil.runtime.firmware_node import TELEMETRY_PERIOD
from hil.runtime.manifest import check_e2e_key_fits, recording_e2e_key
from hil.runtime.replay import read_recording

if TYPE_CHECKING:
    from numpy.typing import NDArray

Array = "NDArray[np.float64]"

SERIES = ("t", "theta", "omega", "i_d", "i_q", "t_load", "theta_ref", "omega_ref",
          "theta_hat", "omega_hat", "t_load_hat")
"""Columns every source provides (NaN where unknown). A recording gives no
load_torque_estimate_error_nm: its T̂_l and T_l frames are quantised to 1/1024 N*m, the
size of the error itself."""


@dataclass(frozen=True, slots=True, kw_only=True)
class FaultEvent:
    """One entry of a fault timeline: ``kind`` from ``start_s`` for ``duration_s`` (0: an
    instant), simulated s, with whatever else the source said in ``detail``."""

    kind: str
    start_s: float
    duration_s: float
    detail: str = ""


@dataclass(frozen=True, slots=True, kw_only=True)
class RunData:
    """One run, whatever it came from.

    ``series`` holds :data:`SERIES` (equal lengths; per control step for a run directory,
    per telemetry group for a recording); ``vector_t``/``vector`` the switching states
    over time (empty for FOC); ``latency_us`` raw latencies when known, else
    ``histogram`` (edges, counts) from timing.json.
    """

    label: str
    source: Path
    kind: str  # "run" or "recording"
    control_period: float
    series: dict[str, NDArray[np.float64]]
    vector_t: NDArray[np.float64]
    vector: NDArray[np.int64]
    metrics: dict[str, Any]
    timing: dict[str, Any] | None = None
    shadow: dict[str, Any] | None = None
    latency_us: NDArray[np.float64] | None = None
    histogram: tuple[list[float], list[int]] | None = None
    faults: list[FaultEvent] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    response: tuple[dict[str, Any], str | None] | None = None
    """A ``hil response`` folder's ``response.json`` and Bode figure (data URI)."""


def load_source(path: str | Path, *, node_id: int = 1, e2e_key: int | None = None) -> RunData:
    """A run directory or a recording as :class:`RunData`.

    A recording is decoded with ``e2e_key`` (``--e2e-key``), else the key of the
    ``manifest.json`` next to it, else 0 (:func:`~hil.runtime.manifest.recording_e2e_key`).

    Raises
    ------
    ConfigError
        Missing path, a directory without ``trace.npz`` and ``metrics.json``, an
        unreadable file, a recording without measurement frames, or one whose protected
        frames all fail their E2E check (wrong key).
    """
    p = Path(path)
    if p.is_dir():
        response = load_response(p)
        run_dir = first_run_dir(p) if response is not None else None
        if response is not None and run_dir is not None and not (p / "trace.npz").is_file():
            return dataclasses.replace(_load_run_dir(run_dir), label=p.name, source=p,
                                       response=response)
        return _load_run_dir(p)
    if p.is_file():
        return _load_recording(p, node_id, recording_e2e_key(p, e2e_key))
    raise ConfigError(f"{p}: no such run directory or recording")


def _read_json(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: unreadable JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a JSON object")
    return data


def fault_events(*sections: Any) -> list[FaultEvent]:
    """Fault entries from ``faults`` sections of metrics.json / timing.json.

    Accepts a list of entries (``kind``, ``start_s``, ``duration_s``, parameters) or an
    object holding such a list under ``schedule``/``events``/``injected``; other shapes
    give no events (the section is still shown as a table).
    """
    events: list[FaultEvent] = []
    for section in sections:
        entries: Any = section
        if isinstance(section, dict):
            entries = next((section[k] for k in ("schedule", "events", "injected")
                            if isinstance(section.get(k), list)), [])
        if not isinstance(entries, list):
            continue
        for e in entries:
            if not isinstance(e, dict) or "kind" not in e:
                continue
            start = _number(e.get("start_s", e.get("t_s", 0.0)))
            duration = _number(e.get("duration_s", 0.0))
            rest = {k: v for k, v in e.items() if k not in ("kind", "start_s", "duration_s")}
            events.append(FaultEvent(kind=str(e["kind"]), start_s=start,
                                     duration_s=duration if math.isfinite(duration) else 0.0,
                                     detail=", ".join(f"{k}={v}" for k, v in rest.items())))
    return events


def _number(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def _load_run_dir(path: Path) -> RunData:
    trace_path = path / "trace.npz"
    metrics = _read_json(path / "metrics.json")
    if metrics is None or not trace_path.is_file():
        raise ConfigError(f"{path}: not a run directory (needs trace.npz and metrics.json)")
    try:
        with np.load(trace_path, allow_pickle=False) as z:
            cols = {k: np.asarray(z[k]) for k in z.files}
    except (OSError, ValueError, KeyError) as exc:
        raise ConfigError(f"{trace_path}: unreadable trace: {exc}") from exc
    missing = [k for k in SERIES if k not in cols]
    if missing:
        raise ConfigError(f"{trace_path}: missing columns {', '.join(missing)}")
    series = {k: np.asarray(cols[k], dtype=np.float64) for k in SERIES}
    t = series["t"]
    dt = float(t[1] - t[0]) if t.size > 1 else math.nan
    vector = np.asarray(cols.get("vector", np.zeros(0)), dtype=np.int64)
    is_mpc = vector.size > 0 and bool(np.all(vector >= 0))
    timing = _read_json(path / "timing.json")
    shadow = _read_json(path / "shadow.json")
    histogram = None
    if timing is not None and isinstance(timing.get("histogram_us"), dict):
        h = timing["histogram_us"]
        histogram = (list(h.get("edges_us", [])), list(h.get("counts", [])))
    faults = fault_events(metrics.get("faults"), (timing or {}).get("faults"))
    return RunData(
        label=path.name, source=path, kind="run", control_period=dt, series=series,
        vector_t=t if is_mpc else np.zeros(0), vector=vector if is_mpc else np.zeros(0, int),
        metrics=metrics, timing=timing, shadow=shadow, histogram=histogram, faults=faults)


@dataclass(slots=True)
class _Decoded:
    """Accumulates a recording's frames (per measurement step k)."""

    steps: int = 0
    last_counter: int = -1
    meas_ts: dict[int, float] = field(default_factory=dict)
    latency_us: list[float] = field(default_factory=list)
    vec_k: list[int] = field(default_factory=list)
    vec: list[int] = field(default_factory=list)
    tele: dict[int, dict[str, float]] = field(default_factory=dict)
    tele_k: list[int] = field(default_factory=list)
    truth: dict[int, dict[str, float]] = field(default_factory=dict)
    pos: TelemetryPosition | None = None
    spd: TelemetrySpeed | None = None
    xpos: TruthPosition | None = None
    faults: list[tuple[int, str, str]] = field(default_factory=list)
    last_faults: dict[str, Fault] = field(default_factory=dict)

    def step_of(self, counter: int) -> int:
        """Step index of the latest measurement with this counter."""
        return self.steps - 1 - ((self.last_counter - counter) % 256)


def _load_recording(path: Path, node_id: int, e2e_key: int) -> RunData:
    codec = Codec(node_id=node_id, e2e_key=e2e_key)
    rx = FrameReceiver(codec)
    d = _Decoded()
    for msg in read_recording(path):
        if msg.is_extended_id:
            continue
        frame = rx.handle(msg.arbitration_id, msg.data, msg.timestamp)
        if frame is not None:
            _take(d, frame.payload, msg.timestamp)
    check_e2e_key_fits(path, rx.stats, codec)
    if d.steps == 0:
        raise ConfigError(f"{path}: no Measurement frame of node {node_id} in the recording")
    if len(d.tele_k) > 1:
        per_group = float(np.median(np.diff(np.asarray(d.tele_k))))
        dt = TELEMETRY_PERIOD / per_group
        note = (f"T_s = {dt * 1e6:.1f} µs read off the telemetry spacing "
                f"({per_group:.0f} measurements per 1 ms group)")
    else:
        dt = 25e-6
        note = "T_s unknown (fewer than two telemetry groups): 25 µs assumed"
    ks = sorted(set(d.tele) & set(d.truth))
    series = {name: np.full(len(ks), np.nan) for name in SERIES}
    for i, k in enumerate(ks):
        series["t"][i] = k * dt
        for name, value in {**d.tele[k], **d.truth[k]}.items():
            series[name][i] = value
    vec_t = np.asarray(d.vec_k, dtype=np.float64) * dt
    vector = np.asarray(d.vec, dtype=np.int64)
    stats = rx.stats
    metrics = _recording_metrics(series, vector, d.steps, dt, stats.frames)
    metrics.update(frames_lost=stats.lost, frames_corrupt=stats.corrupt,
                   frames_duplicate=stats.duplicate, frames_out_of_order=stats.out_of_order)
    faults = [FaultEvent(kind=f"{who} {what}", start_s=k * dt, duration_s=0.0,
                         detail="heartbeat fault bits")
              for k, who, what in d.faults]
    return RunData(
        label=path.name, source=path, kind="recording", control_period=dt, series=series,
        vector_t=vec_t, vector=vector, metrics=metrics,
        latency_us=np.asarray(d.latency_us, dtype=np.float64), faults=faults,
        notes=[note, "true states, references and estimates from the 1 kHz truth and "
               "telemetry frames (float32 / scaled integers of the DBC)"])


def _take(d: _Decoded, payload: Any, ts: float) -> None:
    if isinstance(payload, Measurement):
        d.meas_ts[d.steps] = ts
        d.meas_ts.pop(d.steps - 256, None)
        d.steps += 1
        d.last_counter = payload.counter
    elif isinstance(payload, GateCommand | PwmCommand):
        if d.steps == 0:
            return
        k = d.step_of(payload.counter)
        sent = d.meas_ts.get(k)
        if sent is not None:
            d.latency_us.append((ts - sent) * 1e6)
        if isinstance(payload, GateCommand):
            d.vec_k.append(k)
            d.vec.append(payload.vector)
    elif isinstance(payload, TelemetryPosition):
        d.pos = payload
    elif isinstance(payload, TelemetrySpeed):
        d.spd = payload
    elif isinstance(payload, TelemetryStep):
        if d.pos is not None and d.spd is not None and d.steps:
            k = d.step_of(payload.meas_counter)
            d.tele[k] = {"theta_ref": d.pos.theta_ref, "theta_hat": d.pos.theta_hat,
                         "omega_ref": d.spd.omega_ref, "omega_hat": d.spd.omega_hat,
                         "t_load_hat": d.spd.t_load_hat}
            d.tele_k.append(k)
        d.pos = d.spd = None
    elif isinstance(payload, TruthPosition):
        d.xpos = payload
    elif isinstance(payload, TruthCurrent):
        if d.xpos is not None and d.steps:
            k = d.step_of(payload.meas_counter)
            d.truth[k] = {"theta": d.xpos.theta, "omega": d.xpos.omega,
                          "t_load": d.xpos.t_load, "i_d": payload.i_d, "i_q": payload.i_q}
        d.xpos = None
    elif isinstance(payload, Heartbeat):
        who = payload.role.name.lower()
        if payload.faults != d.last_faults.get(who, Fault.NONE) and payload.faults:
            names = "|".join(f.name or "?" for f in Fault if f and f in payload.faults)
            d.faults.append((max(d.steps - 1, 0), who, names))
        d.last_faults[who] = payload.faults


def _recording_metrics(series: dict[str, NDArray[np.float64]], vector: NDArray[np.int64],
                       steps: int, dt: float, frames: Any) -> dict[str, Any]:
    """What a recording alone can tell (at the 1 kHz telemetry/truth rate)."""
    e_th = series["theta_ref"] - series["theta"]
    e_w = series["omega_ref"] - series["omega"]
    ok = np.isfinite(e_th)
    transitions = 0
    if vector.size > 1:
        changed = np.bitwise_xor(vector[1:], vector[:-1])
        transitions = int(sum(int(np.count_nonzero(changed & bit)) for bit in (1, 2, 4)))
    duration = steps * dt
    pwm = int(frames.get("PwmCommand", 0))
    gate = int(frames.get("GateCommand", 0))
    return {
        "controller": "fcs-mpc" if gate else ("foc" if pwm else None),
        "steps": steps,
        "sim_time_s": duration,
        "position_error_rms_rad": float(np.sqrt(np.mean(e_th[ok] ** 2))) if ok.any() else None,
        "position_error_max_rad": float(np.max(np.abs(e_th[ok]))) if ok.any() else None,
        "speed_error_rms_rad_s": float(np.sqrt(np.mean(e_w[ok] ** 2))) if ok.any() else None,
        "switching_frequency_hz": transitions / (6 * duration) if vector.size else None,
        "frames": dict(frames),
    }
