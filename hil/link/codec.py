"""The DBC codec: dataclasses <-> (CAN ID, payload bytes), with AUTOSAR E2E.

One :class:`Codec` per node process, built once from the DBC (compiled by cantools,
message objects, E2E tables and identifiers precomputed). The hot frames
(``Measurement``, ``GateCommand``, ``PwmCommand``) go through cantools with
``scaling=False``, so the integer codes of :mod:`firmware_model.signals` map 1:1 onto the
raw signal values; an offline run and a bus run see bit-identical values. Nothing packs
bytes by hand: cantools lays the signals out, :mod:`hil.link.e2e` fills the CRC bytes.

Identifiers: the DBC defines node 1; the codec moves every frame to ``node_id << 5 | cmd``.
"""

from __future__ import annotations

import hashlib
import importlib.resources
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cantools
import cantools.database
import cantools.database.errors

from firmware_model.drive import DriveState
from firmware_model.signals import DUTY_CODE_MAX, Command, GateCommand, Measurement, PwmCommand
from hil.errors import ConfigError
from hil.link.e2e import E2eProfile2, E2eProfile5
from hil.link.errors import CrcError, DlcError, SignalValueError, UnknownIdError
from hil.link.frames import (
    FAULT_SIGNALS,
    VECTOR_NONE,
    BenchCommand,
    BenchControl,
    DecodedFrame,
    Fault,
    FirmwareTelemetry,
    Heartbeat,
    NodeRole,
    NodeState,
    PlantTruth,
    RunMode,
    TelemetryPosition,
    TelemetrySpeed,
    TelemetryStep,
    TruthCurrent,
    TruthPosition,
)
from hil.link.motion import MotionCodec

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping

    from hil.config import BenchConfig
    from hil.link.motion import MotionPayload

DBC_NODE_ID = 1
"""The node id the DBC file itself is written for."""
NODE_ID_SHIFT = 5
"""CAN ID = node_id << NODE_ID_SHIFT | cmd (ODrive style)."""
CMD_MASK = (1 << NODE_ID_SHIFT) - 1
MAX_NODE_ID = (1 << (11 - NODE_ID_SHIFT)) - 1

MEASUREMENT = "Measurement"
GATE_COMMAND = "GateCommand"
PWM_COMMAND = "PwmCommand"
BENCH_CONTROL = "BenchControl"
PLANT_HEARTBEAT = "PlantHeartbeat"
FIRMWARE_HEARTBEAT = "FirmwareHeartbeat"
TELEMETRY_POSITION = "FirmwareTelemetryPosition"
TELEMETRY_SPEED = "FirmwareTelemetrySpeed"
TELEMETRY_STEP = "FirmwareTelemetryStep"
TRUTH_POSITION = "PlantTruthPosition"
TRUTH_CURRENT = "PlantTruthCurrent"

_NOT_AVAILABLE_16 = -32768

Frame = tuple[int, bytes]
"""(CAN identifier, payload bytes)."""


def default_dbc_path() -> Path:
    """Locate ``hil_pmsm.dbc``: package data ``hil/link/data`` first, then ``<repo>/dbc``.

    Raises
    ------
    ConfigError
        If neither exists.
    """
    resource = importlib.resources.files("hil.link").joinpath("data/hil_pmsm.dbc")
    if resource.is_file():
        return Path(str(resource))
    repo = Path(__file__).resolve().parents[2] / "dbc" / "hil_pmsm.dbc"
    if repo.is_file():
        return repo
    raise ConfigError(f"cannot find hil_pmsm.dbc (looked in package data and {repo})")


def load_dbc(dbc_path: str | Path | None = None) -> tuple[Path, cantools.database.can.Database]:
    """(path, database) of ``dbc_path`` (default :func:`default_dbc_path`), loaded strictly.

    Raises
    ------
    ConfigError
        The file cannot be read, is no valid DBC, or holds no CAN database.

    Examples
    --------
    >>> path, db = load_dbc()
    >>> path.name, db.get_message_by_name("Measurement").frame_id
    ('hil_pmsm.dbc', 33)
    """
    path = Path(dbc_path) if dbc_path is not None else default_dbc_path()
    try:
        db = cantools.database.load_file(str(path), database_format="dbc", strict=True)
    except (OSError, cantools.database.errors.Error) as exc:
        raise ConfigError(f"cannot load DBC {path}: {exc}") from exc
    if not isinstance(db, cantools.database.can.Database):
        raise ConfigError(f"{path} is not a CAN database")
    return path, db


def layout_hash(db: cantools.database.can.Database) -> int:
    """16-bit hash of the frame and signal layout (what the heartbeats carry as DbcHash).

    Comments and attributes do not change it; any identifier, length, bit position, size,
    signedness, type or scaling does.
    """
    parts: list[str] = []
    for msg in sorted(db.messages, key=lambda m: m.frame_id):
        parts.append(f"{msg.name}:{msg.frame_id}:{msg.length}")
        for sig in sorted(msg.signals, key=lambda s: s.start):
            parts.append(
                f" {sig.name},{sig.start},{sig.length},{sig.byte_order},{sig.is_signed},"
                f"{sig.is_float},{sig.scale!r},{sig.offset!r}"
            )
    digest = hashlib.sha256("\n".join(parts).encode()).digest()
    return int.from_bytes(digest[-2:], "big")


@dataclass(frozen=True, slots=True)
class _Scaled:
    """Raw limits and scale of one integer signal (offset 0 throughout the DBC)."""

    scale: float
    raw_min: int
    raw_max: int

    def to_raw(self, value: float) -> int:
        raw = round(value / self.scale)
        return self.raw_min if raw < self.raw_min else min(raw, self.raw_max)


def _scaled(msg: Any, name: str, *, reserve_min: bool = False) -> _Scaled:
    sig = msg.get_signal_by_name(name)
    lo, hi = (
        (-(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1)
        if sig.is_signed
        else (
            0,
            (1 << sig.length) - 1,
        )
    )
    return _Scaled(float(sig.scale), lo + 1 if reserve_min else lo, hi)


@dataclass(frozen=True, slots=True)
class SensorLayout:
    """The sensor codes the DBC's Measurement carries (the single source of truth).

    ============== ==== ==============================================
    adc_bits       -    width of the signed ADC code (``I_a``, ``I_b``)
    adc_lsb        A    current per ADC code (the signals' scale)
    adc_code_min   -    lowest code (-2**(adc_bits-1))
    adc_code_max   -    highest code (2**(adc_bits-1) - 1)
    encoder_counts -    encoder counts per turn (2**width of ``Encoder``)
    ============== ==== ==============================================
    """

    adc_bits: int
    adc_lsb: float
    adc_code_min: int
    adc_code_max: int
    encoder_counts: int


def check_sensors_fit(config: BenchConfig, codec: Codec) -> None:
    """Refuse (ConfigError, exit 2) a ``[sensors]`` model the DBC's Measurement cannot carry.

    The offline twin would quantise with the config's ADC and encoder while the bus carries
    the DBC's codes: the two must be the same model, so a mismatch is an error naming both.

    Examples
    --------
    >>> from hil.config import BenchConfig
    >>> check_sensors_fit(BenchConfig.from_toml("bench_configs/paper_foc.toml"), Codec())
    """
    s, d = config.sensors, codec.sensor_layout
    where = f"{config.path or config.name}: [sensors]"
    dbc = f"the DBC {codec.dbc_path.name}"
    problems = []
    if s.adc_bits != d.adc_bits:
        problems.append(f"adc_bits = {s.adc_bits}, but {dbc} has Measurement.I_a/I_b as "
                        f"{d.adc_bits}-bit codes")
    if not math.isclose(s.adc_lsb, d.adc_lsb, rel_tol=1e-9, abs_tol=0.0):
        problems.append(f"adc_lsb = {s.adc_lsb!r} A, but {dbc} scales Measurement.I_a/I_b by "
                        f"{d.adc_lsb!r} A per code")
    if s.encoder_counts != d.encoder_counts:
        problems.append(f"encoder_counts = {s.encoder_counts}, but {dbc} has Measurement."
                        f"Encoder for {d.encoder_counts} counts per turn")
    if problems:
        raise ConfigError(f"{where} does not fit the bus: " + "; ".join(problems)
                          + " (change the config, or the DBC and every node with it)")


def _saturating(value: float, s: _Scaled) -> int:
    if math.isnan(value):
        return 0
    if math.isinf(value):
        return s.raw_max if value > 0 else s.raw_min
    return s.to_raw(value)


class Codec:
    """Encode and decode every frame of the bench's DBC for one node id.

    Parameters
    ----------
    dbc_path : str or Path, optional
        The DBC; default :func:`default_dbc_path`.
    node_id : int
        Axis node id 0..63 (default 1); identifiers become ``node_id << 5 | cmd``.

    Raises
    ------
    ConfigError
        Bad node id, unreadable DBC, or a DBC whose identifiers are not for node 1.

    Examples
    --------
    >>> codec = Codec(node_id=1)
    >>> frame_id, data = codec.encode_measurement(Measurement(7, -32, 64, 1000))
    >>> hex(frame_id), len(data)
    ('0x21', 8)
    >>> codec.decode(frame_id, data, 0.0).payload
    Measurement(counter=7, i_a_code=-32, i_b_code=64, encoder_count=1000)
    """

    def __init__(self, dbc_path: str | Path | None = None, *, node_id: int = 1) -> None:
        if not 0 <= node_id <= MAX_NODE_ID:
            raise ConfigError(f"node_id must be 0..{MAX_NODE_ID}, got {node_id!r}")
        path, db = load_dbc(dbc_path)
        self.dbc_path = path
        self.node_id = node_id
        self.database = db
        self.layout_hash = layout_hash(db)
        self._msgs: dict[str, Any] = {}
        self.frame_ids: Mapping[str, int] = {}
        ids: dict[str, int] = {}
        for msg in db.messages:
            if msg.is_extended_frame or msg.frame_id >> NODE_ID_SHIFT != DBC_NODE_ID:
                raise ConfigError(
                    f"{path}: message {msg.name} has id {msg.frame_id:#x}, not a node-"
                    f"{DBC_NODE_ID} standard id"
                )
            self._msgs[msg.name] = msg
            ids[msg.name] = (node_id << NODE_ID_SHIFT) | (msg.frame_id & CMD_MASK)
        self.frame_ids = ids
        self.names: Mapping[int, str] = {fid: name for name, fid in ids.items()}
        self.lengths: Mapping[str, int] = {m.name: int(m.length) for m in db.messages}
        try:
            self._init_hot_paths()
        except KeyError as exc:
            raise ConfigError(f"{path}: missing message or signal {exc}") from exc
        self._tx_counter: dict[str, int] = dict.fromkeys(ids, 0)
        try:
            self.motion = MotionCodec(self._msgs, ids, self.next_counter, self.set_counter)
        except KeyError as exc:
            raise ConfigError(f"{path}: missing message or signal {exc}") from exc
        for fid, dec in self.motion.decoders().items():
            self._decoders[fid] = self._motion_decoder(dec)

    def _motion_decoder(
        self, dec: Callable[[int, bytes], tuple[str, int, MotionPayload]]
    ) -> Callable[[int, bytes, float], DecodedFrame]:
        def decode(frame_id: int, data: bytes, ts: float) -> DecodedFrame:
            name, counter, payload = dec(frame_id, data)
            return self._frame(self._msgs[name], frame_id, ts, counter, payload)
        return decode

    # ------------------------------------------------------------------ setup
    def _init_hot_paths(self) -> None:
        m = self._msgs
        self._m_meas = m[MEASUREMENT]
        self._m_gate = m[GATE_COMMAND]
        self._m_pwm = m[PWM_COMMAND]
        self._m_ctrl = m[BENCH_CONTROL]
        self._m_hb = {NodeRole.PLANT: m[PLANT_HEARTBEAT], NodeRole.FIRMWARE: m[FIRMWARE_HEARTBEAT]}
        self._m_tpos = m[TELEMETRY_POSITION]
        self._m_tspd = m[TELEMETRY_SPEED]
        self._m_tstep = m[TELEMETRY_STEP]
        self._m_xpos = m[TRUTH_POSITION]
        self._m_xcur = m[TRUTH_CURRENT]
        ids = self.frame_ids
        self.e2e: Mapping[str, E2eProfile5 | E2eProfile2] = {
            MEASUREMENT: E2eProfile5(ids[MEASUREMENT]),
            GATE_COMMAND: E2eProfile5(ids[GATE_COMMAND]),
            BENCH_CONTROL: E2eProfile5(ids[BENCH_CONTROL]),
            PLANT_HEARTBEAT: E2eProfile5(ids[PLANT_HEARTBEAT]),
            FIRMWARE_HEARTBEAT: E2eProfile5(ids[FIRMWARE_HEARTBEAT]),
            PWM_COMMAND: E2eProfile2(tuple((ids[PWM_COMMAND] + c) % 256 for c in range(16))),
        }
        self._p_meas = self.e2e[MEASUREMENT]
        self._p_gate = self.e2e[GATE_COMMAND]
        self._p_ctrl = self.e2e[BENCH_CONTROL]
        self._p_pwm = self.e2e[PWM_COMMAND]
        adc = _scaled(self._m_meas, "I_a")
        if _scaled(self._m_meas, "I_b") != adc:
            raise ConfigError(f"{self.dbc_path}: Measurement.I_a and I_b differ in layout")
        enc = self._m_meas.get_signal_by_name("Encoder")
        self.sensor_layout = SensorLayout(
            adc_bits=int(self._m_meas.get_signal_by_name("I_a").length), adc_lsb=adc.scale,
            adc_code_min=adc.raw_min, adc_code_max=adc.raw_max,
            encoder_counts=1 << int(enc.length))
        self._adc_min, self._adc_max = adc.raw_min, adc.raw_max
        self._encoder_max = self.sensor_layout.encoder_counts - 1
        self._p_hb = {ids[PLANT_HEARTBEAT]: self.e2e[PLANT_HEARTBEAT],
                      ids[FIRMWARE_HEARTBEAT]: self.e2e[FIRMWARE_HEARTBEAT]}
        self._s_omega = _scaled(self._m_tspd, "OmegaRef")
        self._s_tload_hat = _scaled(self._m_tspd, "TLoadHat", reserve_min=True)
        self._s_alpha = _scaled(self._m_tspd, "AlphaRef")
        self._s_compute = _scaled(self._m_tstep, "ComputeTime")
        self._s_tload = _scaled(self._m_xpos, "TLoad", reserve_min=True)
        self._s_idq = _scaled(self._m_xcur, "I_d")
        self._s_uptime = {msg.name: _scaled(msg, "Uptime") for msg in self._m_hb.values()}
        self._decoders: dict[int, Callable[[int, bytes, float], DecodedFrame]] = {
            ids[MEASUREMENT]: self._dec_measurement,
            ids[GATE_COMMAND]: self._dec_gate,
            ids[PWM_COMMAND]: self._dec_pwm,
            ids[BENCH_CONTROL]: self._dec_control,
            ids[PLANT_HEARTBEAT]: self._dec_heartbeat,
            ids[FIRMWARE_HEARTBEAT]: self._dec_heartbeat,
            ids[TELEMETRY_POSITION]: self._dec_tpos,
            ids[TELEMETRY_SPEED]: self._dec_tspd,
            ids[TELEMETRY_STEP]: self._dec_tstep,
            ids[TRUTH_POSITION]: self._dec_xpos,
            ids[TRUTH_CURRENT]: self._dec_xcur,
        }

    def next_counter(self, name: str, modulus: int = 256) -> int:
        """Return and advance this codec's transmit counter for message ``name``."""
        value = self._tx_counter[name] % modulus
        self._tx_counter[name] = (value + 1) % modulus
        return value

    def set_counter(self, name: str, value: int) -> None:
        """Set the next transmit counter of message ``name``."""
        self._tx_counter[name] = value

    # ------------------------------------------------------------------ encode
    def encode_measurement(self, m: Measurement) -> Frame:
        """Encode a measurement; its ``counter`` is the E2E profile 5 counter.

        Raises
        ------
        ValueError
            A code outside its field (counter 0..255, ADC and encoder codes as the DBC's
            ``I_a``/``I_b``/``Encoder`` signals hold them: -2048..2047 and 0..65535 as shipped).
        """
        lo, hi = self._adc_min, self._adc_max
        if not (
            0 <= m.counter <= 255
            and lo <= m.i_a_code <= hi
            and lo <= m.i_b_code <= hi
            and 0 <= m.encoder_count <= self._encoder_max
        ):
            raise ValueError(f"measurement out of range: {m!r}")
        raw = self._m_meas.encode(
            {
                "CRC": 0,
                "Counter": m.counter,
                "I_a": m.i_a_code,
                "I_b": m.i_b_code,
                "Encoder": m.encoder_count,
            },
            scaling=False,
            padding=False,
            strict=False,
        )
        return self.frame_ids[MEASUREMENT], self._p_meas.protect(raw)

    def encode_command(self, cmd: Command, *, counter: int | None = None) -> Frame:
        """Encode a gate (profile 5) or PWM (profile 2) command.

        Parameters
        ----------
        cmd : GateCommand or PwmCommand
            ``cmd.counter`` is the echoed measurement counter.
        counter : int, optional
            E2E counter of the command stream; default: this codec's transmit counter.

        Raises
        ------
        ValueError
            Echo counter, vector (0..7) or duty code (0..4095) out of range.
        """
        if isinstance(cmd, GateCommand):
            if not (0 <= cmd.counter <= 255 and 0 <= cmd.vector <= 7):
                raise ValueError(f"gate command out of range: {cmd!r}")
            seq = self.next_counter(GATE_COMMAND) if counter is None else counter & 0xFF
            v = cmd.vector
            raw = self._m_gate.encode(
                {
                    "CRC": 0,
                    "Counter": seq,
                    "MeasCounter": cmd.counter,
                    "S_a": v >> 2,
                    "S_b": (v >> 1) & 1,
                    "S_c": v & 1,
                    "Enable": 1 if cmd.enable else 0,
                },
                scaling=False,
                padding=False,
                strict=False,
            )
            return self.frame_ids[GATE_COMMAND], self._p_gate.protect(raw)
        if not (
            0 <= cmd.counter <= 255
            and 0 <= cmd.duty_a_code <= DUTY_CODE_MAX
            and 0 <= cmd.duty_b_code <= DUTY_CODE_MAX
            and 0 <= cmd.duty_c_code <= DUTY_CODE_MAX
        ):
            raise ValueError(f"PWM command out of range: {cmd!r}")
        seq = self.next_counter(PWM_COMMAND, 16) if counter is None else counter & 0x0F
        raw = self._m_pwm.encode(
            {
                "CRC": 0,
                "Counter": seq,
                "Enable": 1 if cmd.enable else 0,
                "MeasCounter": cmd.counter,
                "Duty_a": cmd.duty_a_code,
                "Duty_b": cmd.duty_b_code,
                "Duty_c": cmd.duty_c_code,
            },
            scaling=False,
            padding=False,
            strict=False,
        )
        return self.frame_ids[PWM_COMMAND], self._p_pwm.protect(raw)

    def encode_control(self, ctrl: BenchControl, *, counter: int | None = None) -> Frame:
        """Encode a ``BenchControl`` frame (profile 5, transmit counter by default)."""
        seq = self.next_counter(BENCH_CONTROL) if counter is None else counter & 0xFF
        raw = self._m_ctrl.encode(
            {
                "CRC": 0,
                "Counter": seq,
                "Command": ctrl.command.value,
                "Mode": ctrl.mode.value,
                "Seed": ctrl.seed,
            },
            scaling=False,
            padding=False,
            strict=False,
        )
        return self.frame_ids[BENCH_CONTROL], self._p_ctrl.protect(raw)

    def encode_heartbeat(self, hb: Heartbeat) -> Frame:
        """Encode a heartbeat; ``hb.role`` selects ``PlantHeartbeat`` or ``FirmwareHeartbeat``.

        Raises
        ------
        ValueError
            A role other than PLANT or FIRMWARE, or ``dbc_hash`` beyond 16 bits.
        """
        msg = self._m_hb.get(hb.role)
        if msg is None:
            raise ValueError(f"no heartbeat frame for role {hb.role}")
        if not 0 <= hb.dbc_hash <= 0xFFFF:
            raise ValueError(f"dbc_hash must fit 16 bits, got {hb.dbc_hash!r}")
        # whole units of the Uptime signal (1 s), wrapping like the field (the firmware's
        # Uptime is shorter: its DriveState shares the last byte)
        up = self._s_uptime[msg.name]
        uptime_raw = int(max(0.0, hb.uptime) // up.scale) % (up.raw_max + 1)
        signals: dict[str, int] = {
            "CRC": 0,
            "Role": hb.role.value,
            "State": hb.state.value,
            "DbcHash": hb.dbc_hash,
            "Counter": hb.counter & 0xFF,
            "Uptime": uptime_raw,
        }
        for name, bit in FAULT_SIGNALS:
            signals[name] = 1 if hb.faults & bit else 0
        if hb.role is NodeRole.FIRMWARE:
            state = hb.drive_state or DriveState.NOT_READY_TO_SWITCH_ON
            signals["DriveState"] = state.value
        raw = msg.encode(signals, scaling=False, padding=False, strict=False)
        frame_id = self.frame_ids[msg.name]
        return frame_id, self._p_hb[frame_id].protect(raw)

    def encode_telemetry(self, t: FirmwareTelemetry) -> tuple[Frame, Frame, Frame]:
        """Encode firmware telemetry as its three frames (position, speed, step)."""
        ids = self.frame_ids
        pos = self._m_tpos.encode(
            {"ThetaRef": t.theta_ref, "ThetaHat": t.theta_hat},
            scaling=False,
            padding=False,
            strict=False,
        )
        so = self._s_omega
        tl = (
            _NOT_AVAILABLE_16
            if math.isnan(t.t_load_hat)
            else _saturating(t.t_load_hat, self._s_tload_hat)
        )
        spd = self._m_tspd.encode(
            {
                "OmegaRef": _saturating(t.omega_ref, so),
                "OmegaHat": _saturating(t.omega_hat, so),
                "TLoadHat": tl,
                "AlphaRef": _saturating(t.alpha_ref, self._s_alpha),
            },
            scaling=False,
            padding=False,
            strict=False,
        )
        step = self._m_tstep.encode(
            {
                "Cost": t.cost,
                "ComputeTime": _saturating(t.compute_us, self._s_compute),
                "MeasCounter": t.meas_counter & 0xFF,
                "Vector": _vector_raw(t.vector),
            },
            scaling=False,
            padding=False,
            strict=False,
        )
        return (
            (ids[TELEMETRY_POSITION], bytes(pos)),
            (ids[TELEMETRY_SPEED], bytes(spd)),
            (ids[TELEMETRY_STEP], bytes(step)),
        )

    def encode_truth(self, x: PlantTruth) -> tuple[Frame, Frame]:
        """Encode plant ground truth as its two frames (position, current)."""
        ids = self.frame_ids
        pos = self._m_xpos.encode(
            {
                "Theta": x.theta,
                "Omega": _saturating(x.omega, self._s_omega),
                "TLoad": _saturating(x.t_load, self._s_tload),
            },
            scaling=False,
            padding=False,
            strict=False,
        )
        cur = self._m_xcur.encode(
            {
                "I_d": _saturating(x.i_d, self._s_idq),
                "I_q": _saturating(x.i_q, self._s_idq),
                "MeasCounter": x.meas_counter & 0xFF,
                "Vector": _vector_raw(x.vector),
            },
            scaling=False,
            padding=False,
            strict=False,
        )
        return (ids[TRUTH_POSITION], bytes(pos)), (ids[TRUTH_CURRENT], bytes(cur))

    # ------------------------------------------------------------------ decode
    def decode(
        self, frame_id: int, data: bytes | bytearray, timestamp: float = 0.0
    ) -> DecodedFrame:
        """Check and decode one received frame (the bus-free handler seam).

        Parameters
        ----------
        frame_id : int
            11-bit CAN identifier.
        data : bytes
            Payload; its length must equal the DBC message length.
        timestamp : float
            Receive time in s, copied into the result.

        Raises
        ------
        UnknownIdError
            Not one of this node's identifiers.
        DlcError
            Wrong payload length.
        CrcError
            E2E CRC mismatch.
        SignalValueError
            A raw value outside its documented range.
        """
        decoder = self._decoders.get(frame_id)
        if decoder is None:
            raise UnknownIdError(
                f"unknown CAN id {frame_id:#05x} for node {self.node_id}", frame_id
            )
        return decoder(frame_id, bytes(data), timestamp)

    def _raw(self, msg: Any, frame_id: int, data: bytes) -> dict[str, Any]:
        if len(data) != msg.length:
            raise DlcError(
                f"{msg.name} ({frame_id:#05x}): {len(data)} bytes, expected {msg.length}",
                frame_id,
            )
        raw: dict[str, Any] = msg.decode(data, decode_choices=False, scaling=False)
        return raw

    def _protected(
        self, msg: Any, e2e: E2eProfile5 | E2eProfile2, frame_id: int, data: bytes
    ) -> dict[str, Any]:
        raw = self._raw(msg, frame_id, data)
        if not e2e.check(data):
            raise CrcError(f"{msg.name} ({frame_id:#05x}): E2E CRC mismatch", frame_id)
        return raw

    def _frame(
        self, msg: Any, frame_id: int, ts: float, counter: int | None, payload: Any
    ) -> DecodedFrame:
        return DecodedFrame(
            name=msg.name,
            frame_id=frame_id,
            node_id=frame_id >> NODE_ID_SHIFT,
            timestamp=ts,
            counter=counter,
            payload=payload,
        )

    def _dec_measurement(self, frame_id: int, data: bytes, ts: float) -> DecodedFrame:
        r = self._protected(self._m_meas, self._p_meas, frame_id, data)
        c = r["Counter"]
        return self._frame(
            self._m_meas, frame_id, ts, c, Measurement(c, r["I_a"], r["I_b"], r["Encoder"])
        )

    def _dec_gate(self, frame_id: int, data: bytes, ts: float) -> DecodedFrame:
        r = self._protected(self._m_gate, self._p_gate, frame_id, data)
        vector = 4 * r["S_a"] + 2 * r["S_b"] + r["S_c"]
        return self._frame(
            self._m_gate, frame_id, ts, r["Counter"],
            GateCommand(r["MeasCounter"], vector, r["Enable"] == 1),
        )

    def _dec_pwm(self, frame_id: int, data: bytes, ts: float) -> DecodedFrame:
        r = self._protected(self._m_pwm, self._p_pwm, frame_id, data)
        duties = (r["Duty_a"], r["Duty_b"], r["Duty_c"])
        if max(duties) > DUTY_CODE_MAX:
            raise SignalValueError(f"PwmCommand: duty code above {DUTY_CODE_MAX}", frame_id)
        return self._frame(
            self._m_pwm, frame_id, ts, r["Counter"],
            PwmCommand(r["MeasCounter"], *duties, r["Enable"] == 1),
        )

    def _dec_control(self, frame_id: int, data: bytes, ts: float) -> DecodedFrame:
        r = self._protected(self._m_ctrl, self._p_ctrl, frame_id, data)
        try:
            ctrl = BenchControl(
                command=BenchCommand(r["Command"]), mode=RunMode(r["Mode"]), seed=r["Seed"]
            )
        except ValueError as exc:
            raise SignalValueError(f"BenchControl: {exc}", frame_id) from exc
        return self._frame(self._m_ctrl, frame_id, ts, r["Counter"], ctrl)

    def _dec_heartbeat(self, frame_id: int, data: bytes, ts: float) -> DecodedFrame:
        msg = self._msgs[self.names[frame_id]]
        r = self._protected(msg, self._p_hb[frame_id], frame_id, data)
        faults = Fault.NONE
        for name, bit in FAULT_SIGNALS:
            if r[name]:
                faults |= bit
        try:
            hb = Heartbeat(
                role=NodeRole(r["Role"]),
                state=NodeState(r["State"]),
                faults=faults,
                dbc_hash=r["DbcHash"],
                counter=r["Counter"],
                uptime=r["Uptime"] * self._s_uptime[msg.name].scale,
                drive_state=(DriveState(r["DriveState"]) if "DriveState" in r else None),
            )
        except ValueError as exc:
            raise SignalValueError(f"{msg.name}: {exc}", frame_id) from exc
        return self._frame(msg, frame_id, ts, r["Counter"], hb)

    def _dec_tpos(self, frame_id: int, data: bytes, ts: float) -> DecodedFrame:
        r = self._raw(self._m_tpos, frame_id, data)
        p = TelemetryPosition(theta_ref=float(r["ThetaRef"]), theta_hat=float(r["ThetaHat"]))
        return self._frame(self._m_tpos, frame_id, ts, None, p)

    def _dec_tspd(self, frame_id: int, data: bytes, ts: float) -> DecodedFrame:
        r = self._raw(self._m_tspd, frame_id, data)
        so = self._s_omega.scale
        tl = r["TLoadHat"]
        p = TelemetrySpeed(
            omega_ref=r["OmegaRef"] * so,
            omega_hat=r["OmegaHat"] * so,
            t_load_hat=math.nan if tl == _NOT_AVAILABLE_16 else tl * self._s_tload_hat.scale,
            alpha_ref=r["AlphaRef"] * self._s_alpha.scale,
        )
        return self._frame(self._m_tspd, frame_id, ts, None, p)

    def _dec_tstep(self, frame_id: int, data: bytes, ts: float) -> DecodedFrame:
        r = self._raw(self._m_tstep, frame_id, data)
        p = TelemetryStep(
            cost=float(r["Cost"]),
            compute_us=r["ComputeTime"] * self._s_compute.scale,
            meas_counter=r["MeasCounter"],
            vector=_vector_value(r["Vector"], frame_id),
        )
        return self._frame(self._m_tstep, frame_id, ts, None, p)

    def _dec_xpos(self, frame_id: int, data: bytes, ts: float) -> DecodedFrame:
        r = self._raw(self._m_xpos, frame_id, data)
        p = TruthPosition(
            theta=float(r["Theta"]),
            omega=r["Omega"] * self._s_omega.scale,
            t_load=r["TLoad"] * self._s_tload.scale,
        )
        return self._frame(self._m_xpos, frame_id, ts, None, p)

    def _dec_xcur(self, frame_id: int, data: bytes, ts: float) -> DecodedFrame:
        r = self._raw(self._m_xcur, frame_id, data)
        s = self._s_idq.scale
        p = TruthCurrent(
            i_d=r["I_d"] * s,
            i_q=r["I_q"] * s,
            meas_counter=r["MeasCounter"],
            vector=_vector_value(r["Vector"], frame_id),
        )
        return self._frame(self._m_xcur, frame_id, ts, None, p)


def _vector_raw(vector: int | None) -> int:
    if vector is None:
        return VECTOR_NONE
    if not 0 <= vector <= 7:
        raise ValueError(f"vector must be 0..7 or None, got {vector!r}")
    return vector


def _vector_value(raw: int, frame_id: int) -> int | None:
    if raw == VECTOR_NONE:
        return None
    if raw > 7:
        raise SignalValueError(f"vector code {raw} is reserved", frame_id)
    return raw
