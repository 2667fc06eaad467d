"""The DBC codec: dataclasses <-> (CAN ID, payload bytes), with AUTOSAR E2E.

One :class:`Codec` per node process, built once from the DBC's
:class:`~hil.link.catalogue.Catalogue` (compiled by cantools, message objects, E2E tables,
identifiers and scales precomputed); the codec adds what is one sender's own, its transmit
counters (:meth:`Codec.sibling`: another sender on the same catalogue). The hot frames
(``Measurement``, ``GateCommand``, ``PwmCommand``) go through cantools with
``scaling=False``, so the integer codes of :mod:`firmware_model.signals` map 1:1 onto the
raw signal values; an offline run and a bus run see bit-identical values. Nothing packs
bytes by hand: cantools lays the signals out, :mod:`hil.link.e2e` fills the CRC bytes.

Identifiers: the DBC defines node 1; the codec moves every frame to ``node_id << 5 | cmd``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from firmware_model.drive import DriveState
from firmware_model.signals import DUTY_CODE_MAX, Command, GateCommand, Measurement, PwmCommand
from hil.errors import ConfigError
from hil.link.catalogue import (
    BENCH_CONTROL,
    FIRMWARE_HEARTBEAT,
    GATE_COMMAND,
    MEASUREMENT,
    NODE_ID_SHIFT,
    PLANT_HEARTBEAT,
    PWM_COMMAND,
    TELEMETRY_POSITION,
    TELEMETRY_SPEED,
    TELEMETRY_STEP,
    TRUTH_CURRENT,
    TRUTH_POSITION,
    Catalogue,
    Scaled,
)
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
    from pathlib import Path

    from hil.link.e2e import E2eProfile2, E2eProfile5
    from hil.link.motion import MotionPayload

__all__ = [  # the message names of the catalogue too
    "BENCH_CONTROL", "FIRMWARE_HEARTBEAT", "GATE_COMMAND", "MEASUREMENT", "PLANT_HEARTBEAT",
    "PWM_COMMAND", "TELEMETRY_POSITION", "TELEMETRY_SPEED", "TELEMETRY_STEP",
    "TRUTH_CURRENT", "TRUTH_POSITION", "Codec", "Frame",
]

_NOT_AVAILABLE_16 = -32768

Frame = tuple[int, bytes]
"""(CAN identifier, payload bytes)."""


def _saturating(value: float, s: Scaled) -> int:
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
    e2e_key : int
        The run's 16-bit E2E key folded into every DataID (:mod:`hil.link.e2e`): a frame
        protected under another key fails its check here. 0 (the default) is the DBC as
        its comments define it.
    catalogue : Catalogue, optional
        A catalogue already loaded (its node id and key are used; the others are ignored).

    Raises
    ------
    ConfigError
        Bad node id or key, unreadable DBC, or a DBC whose identifiers are not for node 1.

    Examples
    --------
    >>> codec = Codec(node_id=1)
    >>> frame_id, data = codec.encode_measurement(Measurement(7, -32, 64, 1000))
    >>> hex(frame_id), len(data)
    ('0x21', 8)
    >>> codec.decode(frame_id, data, 0.0).payload
    Measurement(counter=7, i_a_code=-32, i_b_code=64, encoder_count=1000)
    """

    def __init__(self, dbc_path: str | Path | None = None, *, node_id: int = 1,
                 e2e_key: int = 0, catalogue: Catalogue | None = None) -> None:
        cat = catalogue if catalogue is not None else Catalogue(dbc_path, node_id=node_id,
                                                                e2e_key=e2e_key)
        self.catalogue = cat
        """The DBC's messages and layout (shared with :meth:`sibling` codecs)."""
        self.dbc_path = cat.dbc_path
        self.node_id = cat.node_id
        self.e2e_key = cat.e2e_key
        """The run's E2E key (0: the DBC as written)."""
        self.database = cat.database
        self.layout_hash = cat.layout_hash
        self.frame_ids: Mapping[str, int] = cat.frame_ids
        self.names: Mapping[int, str] = cat.names
        self.lengths: Mapping[str, int] = cat.lengths
        self.e2e: Mapping[str, E2eProfile5 | E2eProfile2] = cat.e2e
        self.sensor_layout = cat.sensor_layout
        self._msgs = cat.messages
        self._init_hot_paths()
        self._tx_counter: dict[str, int] = dict.fromkeys(cat.frame_ids, 0)
        try:
            self.motion = MotionCodec(self._msgs, cat.frame_ids, self.next_counter,
                                      self.set_counter, e2e_key=cat.e2e_key)
        except KeyError as exc:
            raise ConfigError(f"{cat.dbc_path}: missing message or signal {exc}") from exc
        for fid, dec in self.motion.decoders().items():
            self._decoders[fid] = self._motion_decoder(dec)

    def sibling(self) -> Codec:
        """Another sender's codec on the same catalogue: its own transmit counters, nothing
        loaded again (a node's copy of its peer's sender, the offline twin's two nodes)."""
        return Codec(catalogue=self.catalogue)

    def _motion_decoder(
        self, dec: Callable[[int, bytes], tuple[str, int, MotionPayload]]
    ) -> Callable[[int, bytes, float], DecodedFrame]:
        def decode(frame_id: int, data: bytes, ts: float) -> DecodedFrame:
            name, counter, payload = dec(frame_id, data)
            return self._frame(self._msgs[name], frame_id, ts, counter, payload)
        return decode

    # ------------------------------------------------------------------ setup
    def _init_hot_paths(self) -> None:
        cat = self.catalogue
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
        self._p_meas = self.e2e[MEASUREMENT]
        self._p_gate = self.e2e[GATE_COMMAND]
        self._p_ctrl = self.e2e[BENCH_CONTROL]
        self._p_pwm = self.e2e[PWM_COMMAND]
        layout = self.sensor_layout
        self._adc_min, self._adc_max = layout.adc_code_min, layout.adc_code_max
        self._encoder_max = layout.encoder_counts - 1
        self._p_hb = {ids[PLANT_HEARTBEAT]: self.e2e[PLANT_HEARTBEAT],
                      ids[FIRMWARE_HEARTBEAT]: self.e2e[FIRMWARE_HEARTBEAT]}
        self._s_omega_ref = cat.scale(TELEMETRY_SPEED, "OmegaRef")
        self._s_omega_hat = cat.scale(TELEMETRY_SPEED, "OmegaHat")
        self._s_tload_hat = cat.scale(TELEMETRY_SPEED, "TLoadHat")
        self._s_alpha = cat.scale(TELEMETRY_SPEED, "AlphaRef")
        self._s_compute = cat.scale(TELEMETRY_STEP, "ComputeTime")
        self._s_omega = cat.scale(TRUTH_POSITION, "Omega")
        self._s_tload = cat.scale(TRUTH_POSITION, "TLoad")
        self._s_i_d = cat.scale(TRUTH_CURRENT, "I_d")
        self._s_i_q = cat.scale(TRUTH_CURRENT, "I_q")
        self._s_uptime = {msg.name: cat.scale(msg.name, "Uptime")
                          for msg in self._m_hb.values()}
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
            scaling=False, padding=False, strict=False,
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
                scaling=False, padding=False, strict=False,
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
            scaling=False, padding=False, strict=False,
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
            scaling=False, padding=False, strict=False,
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
            scaling=False, padding=False, strict=False,
        )
        tl = (
            _NOT_AVAILABLE_16
            if math.isnan(t.t_load_hat)
            else _saturating(t.t_load_hat, self._s_tload_hat)
        )
        spd = self._m_tspd.encode(
            {
                "OmegaRef": _saturating(t.omega_ref, self._s_omega_ref),
                "OmegaHat": _saturating(t.omega_hat, self._s_omega_hat),
                "TLoadHat": tl,
                "AlphaRef": _saturating(t.alpha_ref, self._s_alpha),
            },
            scaling=False, padding=False, strict=False,
        )
        step = self._m_tstep.encode(
            {
                "Cost": t.cost,
                "ComputeTime": _saturating(t.compute_us, self._s_compute),
                "MeasCounter": t.meas_counter & 0xFF,
                "Vector": _vector_raw(t.vector),
            },
            scaling=False, padding=False, strict=False,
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
            scaling=False, padding=False, strict=False,
        )
        cur = self._m_xcur.encode(
            {
                "I_d": _saturating(x.i_d, self._s_i_d),
                "I_q": _saturating(x.i_q, self._s_i_q),
                "MeasCounter": x.meas_counter & 0xFF,
                "Vector": _vector_raw(x.vector),
            },
            scaling=False, padding=False, strict=False,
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
        tl = r["TLoadHat"]
        p = TelemetrySpeed(
            omega_ref=r["OmegaRef"] * self._s_omega_ref.scale,
            omega_hat=r["OmegaHat"] * self._s_omega_hat.scale,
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
        p = TruthCurrent(
            i_d=r["I_d"] * self._s_i_d.scale,
            i_q=r["I_q"] * self._s_i_q.scale,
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
