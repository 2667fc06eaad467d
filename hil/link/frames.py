"""Decoded frames: frozen dataclasses and enums for everything in ``dbc/hil_pmsm.dbc``.

The hot-path payloads (:class:`~firmware_model.signals.Measurement`,
:class:`~firmware_model.signals.GateCommand`, :class:`~firmware_model.signals.PwmCommand`)
are the firmware model's own integer boundary types; this module adds the status,
telemetry, ground-truth and bench-control payloads and the :class:`DecodedFrame` envelope
that :meth:`hil.link.codec.Codec.decode` returns.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from firmware_model.drive import DriveState, StateCommand
from firmware_model.signals import GateCommand, Measurement, PwmCommand
from hil.link.motion import MovePositionFrame, MoveStartFrame, MoveVelocityFrame


class NodeRole(enum.Enum):
    """``Role`` value table of the heartbeats."""

    PLANT = 0
    FIRMWARE = 1
    BENCH = 2
    MONITOR = 3


class NodeState(enum.Enum):
    """``State`` value table of the heartbeats."""

    INIT = 0
    IDLE = 1
    READY = 2
    RUNNING = 3
    STOPPED = 4
    SAFE_STATE = 5
    FAULT = 6


class Fault(enum.IntFlag):
    """Heartbeat fault bits (signals ``Fault_*``; bit i of byte 1)."""

    NONE = 0
    NO_MEASUREMENT = 1 << 0
    NO_COMMAND = 1 << 1
    CORRUPT_FRAMES = 1 << 2
    LOST_FRAMES = 1 << 3
    DEADLINE_MISS = 1 << 4
    OVER_CURRENT = 1 << 5
    DBC_MISMATCH = 1 << 6
    INTERNAL = 1 << 7


FAULT_SIGNALS: tuple[tuple[str, Fault], ...] = (
    ("Fault_NoMeasurement", Fault.NO_MEASUREMENT),
    ("Fault_NoCommand", Fault.NO_COMMAND),
    ("Fault_CorruptFrames", Fault.CORRUPT_FRAMES),
    ("Fault_LostFrames", Fault.LOST_FRAMES),
    ("Fault_DeadlineMiss", Fault.DEADLINE_MISS),
    ("Fault_OverCurrent", Fault.OVER_CURRENT),
    ("Fault_DbcMismatch", Fault.DBC_MISMATCH),
    ("Fault_Internal", Fault.INTERNAL),
)
"""DBC signal name of each fault bit."""


class BenchCommand(enum.Enum):
    """``Command`` value table of ``BenchControl``."""

    NOP = 0
    RESET = 1
    START = 2
    STOP = 3
    EMERGENCY_STOP = 4


class RunMode(enum.Enum):
    """``Mode`` value table of ``BenchControl``."""

    LOCKSTEP = 0
    REALTIME = 1


VECTOR_NONE = 15
"""Raw ``Vector`` value meaning "no switching state" (FOC / PWM)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class Heartbeat:
    """Node status, ~10 Hz (``PlantHeartbeat`` / ``FirmwareHeartbeat``).

    ===============  =====  =============================================
    ``role``         -      who sends it
    ``state``        -      node state
    ``faults``       -      fault bits
    ``dbc_hash``     1      low 16 bits of the sender's DBC layout hash
    ``counter``      1      alive counter = E2E profile 5 counter 0..255
    ``uptime``       s      since start, whole seconds on the wire, wraps at 2048 s
                            (firmware: 256 s)
    ``drive_state``  -      firmware only: CiA 402 drive state (None: plant)
    ===============  =====  =============================================
    """

    role: NodeRole
    state: NodeState
    faults: Fault = Fault.NONE
    dbc_hash: int
    counter: int = 0
    uptime: float = 0.0
    drive_state: DriveState | None = None


@dataclass(frozen=True, slots=True, kw_only=True)
class BenchControl:
    """Orchestrator -> nodes. ``seed`` is the scenario seed (32 bits) for RESET."""

    command: BenchCommand
    mode: RunMode = RunMode.LOCKSTEP
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.seed <= 0xFFFF_FFFF:
            raise ValueError(f"seed must fit 32 bits, got {self.seed!r}")


@dataclass(frozen=True, slots=True, kw_only=True)
class FirmwareTelemetry:
    """Everything the firmware reports at ~1 kHz (three frames).

    ================  ==========  ==========================================
    ``theta_ref``     rad         position reference (multi-turn, float32)
    ``theta_hat``     rad         position estimate (multi-turn, float32)
    ``omega_ref``     rad/s       speed reference, LSB 1/64
    ``omega_hat``     rad/s       speed estimate, LSB 1/64
    ``t_load_hat``    N*m         load estimate, LSB 1/1024; NaN = not available
    ``alpha_ref``     rad/s^2     acceleration reference, LSB 1
    ``cost``          1           winning cost (17), float32; NaN for FOC
    ``compute_us``    µs          firmware step wall time, LSB 0.1, saturating
    ``meas_counter``  1           measurement counter the step answered
    ``vector``        1           applied state 0..7, None for FOC
    ================  ==========  ==========================================

    Values beyond a signal's range saturate at encoding.
    """

    theta_ref: float
    theta_hat: float
    omega_ref: float
    omega_hat: float
    t_load_hat: float = math.nan
    alpha_ref: float = 0.0
    cost: float = math.nan
    compute_us: float = 0.0
    meas_counter: int = 0
    vector: int | None = None


@dataclass(frozen=True, slots=True, kw_only=True)
class TelemetryPosition:
    """Decoded ``FirmwareTelemetryPosition``."""

    theta_ref: float
    theta_hat: float


@dataclass(frozen=True, slots=True, kw_only=True)
class TelemetrySpeed:
    """Decoded ``FirmwareTelemetrySpeed`` (``t_load_hat`` NaN when not available)."""

    omega_ref: float
    omega_hat: float
    t_load_hat: float
    alpha_ref: float


@dataclass(frozen=True, slots=True, kw_only=True)
class TelemetryStep:
    """Decoded ``FirmwareTelemetryStep``."""

    cost: float
    compute_us: float
    meas_counter: int
    vector: int | None


@dataclass(frozen=True, slots=True, kw_only=True)
class PlantTruth:
    """Plant ground truth for monitors, ~1 kHz (two frames).

    ================  =====  =================================
    ``theta``         rad    multi-turn position, float32
    ``omega``         rad/s  LSB 1/64
    ``t_load``        N*m    LSB 1/1024
    ``i_d``, ``i_q``  A      LSB 1/256
    ``meas_counter``  1      measurement sampled at this state
    ``vector``        1      applied state 0..7, None for FOC
    ================  =====  =================================
    """

    theta: float
    omega: float
    t_load: float
    i_d: float
    i_q: float
    meas_counter: int = 0
    vector: int | None = None


@dataclass(frozen=True, slots=True, kw_only=True)
class TruthPosition:
    """Decoded ``PlantTruthPosition``."""

    theta: float
    omega: float
    t_load: float


@dataclass(frozen=True, slots=True, kw_only=True)
class TruthCurrent:
    """Decoded ``PlantTruthCurrent``."""

    i_d: float
    i_q: float
    meas_counter: int
    vector: int | None


Payload = (
    Measurement
    | GateCommand
    | PwmCommand
    | Heartbeat
    | BenchControl
    | TelemetryPosition
    | TelemetrySpeed
    | TelemetryStep
    | TruthPosition
    | TruthCurrent
    | StateCommand
    | MoveStartFrame
    | MoveVelocityFrame
    | MovePositionFrame
)
"""Every payload type :meth:`Codec.decode` can return."""


@dataclass(frozen=True, slots=True, kw_only=True)
class DecodedFrame:
    """One received frame, checked and decoded.

    ==============  ===========================================================
    ``name``        DBC message name (``"Measurement"``, ...)
    ``frame_id``    CAN identifier as received
    ``node_id``     ``frame_id >> 5``
    ``timestamp``   receive time, s (as given to ``decode``)
    ``counter``     E2E counter (8 or 4 bits), heartbeat alive counter, or None
    ``payload``     the decoded dataclass
    ==============  ===========================================================
    """

    name: str
    frame_id: int
    node_id: int
    timestamp: float
    counter: int | None
    payload: Payload
