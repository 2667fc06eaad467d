"""Motion and drive-control frames (cmd 4-7): the bench's side commanding the drive.

``DriveControl`` carries a state command (CiA 402 controlword, simplified); a move is two
frames, ``MoveStart`` (start step, acceleration) followed by ``MoveVelocity`` or
``MovePosition`` with the same ``MoveId``. All four are E2E-protected (profile 5 for
``DriveControl``, profile 2 for the move frames, as ``PwmCommand``). Values are carried
at the DBC's resolution: :meth:`MotionCodec.quantise` gives the move exactly as a receiver
decodes it, so an offline run can execute the very values a bus run sends.

Examples
--------
>>> from firmware_model.drive import VelocityMove
>>> from hil.link.codec import Codec
>>> codec = Codec()
>>> frames = codec.motion.encode_move(VelocityMove(start_step=200, omega_target=200.0,
...                                                alpha=4500.0))
>>> [codec.names[fid] for fid, _ in frames]
['MoveStart', 'MoveVelocity']
>>> asm = MoveAssembler()
>>> [asm.feed(codec.decode(fid, data).payload) for fid, data in frames][-1]
VelocityMove(start_step=200, omega_target=200.0, alpha=4500.0)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from firmware_model.drive import (
    IMMEDIATE,
    DriveCommand,
    MotionMove,
    PositionMoveCommand,
    StateCommand,
    VelocityMove,
)
from hil.link.e2e import E2eProfile2, E2eProfile5, keyed_data_id, keyed_data_ids
from hil.link.errors import CrcError, DlcError, SignalValueError
from hil.link.sequence import DEFAULT_MIN_OK

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping

DRIVE_CONTROL = "DriveControl"
MOVE_START = "MoveStart"
MOVE_VELOCITY = "MoveVelocity"
MOVE_POSITION = "MovePosition"
MOTION_MESSAGES = (DRIVE_CONTROL, MOVE_START, MOVE_VELOCITY, MOVE_POSITION)

_IMMEDIATE_RAW = 0xFFFF_FFFF

Frame = tuple[int, bytes]


@dataclass(frozen=True, slots=True, kw_only=True)
class MoveStartFrame:
    """Decoded ``MoveStart``: move number, start step (IMMEDIATE = -1), alpha rad/s^2."""

    move_id: int
    start_step: int
    alpha: float


@dataclass(frozen=True, slots=True, kw_only=True)
class MoveVelocityFrame:
    """Decoded ``MoveVelocity``: target speed, rad/s."""

    move_id: int
    omega_target: float


@dataclass(frozen=True, slots=True, kw_only=True)
class MovePositionFrame:
    """Decoded ``MovePosition``: absolute target, rad, and speed limit, rad/s."""

    move_id: int
    theta_target: float
    omega_max: float


MotionPayload = StateCommand | MoveStartFrame | MoveVelocityFrame | MovePositionFrame


class MoveRangeError(ValueError):
    """A move value the DBC cannot carry (out of its signal's range)."""


def _step_raw(step: int) -> int:
    if step == IMMEDIATE:
        return _IMMEDIATE_RAW
    if not 0 <= step < _IMMEDIATE_RAW:
        raise MoveRangeError(f"start step {step} outside 0..{_IMMEDIATE_RAW - 1}")
    return step


def _step_value(raw: int) -> int:
    return IMMEDIATE if raw == _IMMEDIATE_RAW else int(raw)


class MotionCodec:
    """Encoder/decoder of the four motion frames (built by :class:`hil.link.codec.Codec`)."""

    def __init__(self, messages: Mapping[str, Any], ids: Mapping[str, int],
                 next_counter: Callable[[str, int], int],
                 set_counter: Callable[[str, int], None], *, e2e_key: int = 0) -> None:
        self._m = {name: messages[name] for name in MOTION_MESSAGES}
        self._ids = {name: ids[name] for name in MOTION_MESSAGES}
        self._next = next_counter
        self._set_counter = set_counter
        self.e2e: dict[str, E2eProfile5 | E2eProfile2] = {
            DRIVE_CONTROL: E2eProfile5(keyed_data_id(ids[DRIVE_CONTROL], e2e_key))}
        for name in (MOVE_START, MOVE_VELOCITY, MOVE_POSITION):
            self.e2e[name] = E2eProfile2(keyed_data_ids(ids[name], e2e_key))
        self._move_id = 0
        self._scale = {
            "alpha": self._signal(MOVE_START, "Alpha"),
            "omega_target": self._signal(MOVE_VELOCITY, "OmegaTarget"),
            "theta_target": self._signal(MOVE_POSITION, "ThetaTarget"),
            "omega_max": self._signal(MOVE_POSITION, "OmegaMax"),
        }

    def _signal(self, msg: str, name: str) -> tuple[float, int, int]:
        sig = self._m[msg].get_signal_by_name(name)
        lo, hi = ((-(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1) if sig.is_signed
                  else (0, (1 << sig.length) - 1))
        if sig.minimum is not None:
            lo = max(lo, round(sig.minimum / sig.scale))
        return float(sig.scale), lo, hi

    def _raw(self, key: str, value: float) -> int:
        scale, lo, hi = self._scale[key]
        raw = round(value / scale)
        if not lo <= raw <= hi:
            raise MoveRangeError(f"{key} = {value!r} outside the DBC's range "
                                 f"{lo * scale:g}..{hi * scale:g} (LSB {scale:g})")
        return raw

    def _encode(self, name: str, signals: dict[str, int], counter_mod: int) -> Frame:
        e2e = self.e2e[name]
        signals = {"CRC": 0, "Counter": self._next(name, counter_mod), **signals}
        raw = self._m[name].encode(signals, scaling=False, padding=False, strict=False)
        return self._ids[name], e2e.protect(raw)

    # ------------------------------------------------------------------ encode
    def encode_state_command(self, cmd: StateCommand) -> Frame:
        """``DriveControl`` for a state command."""
        return self._encode(DRIVE_CONTROL, {"Command": cmd.command.value,
                                            "StartStep": _step_raw(cmd.start_step)}, 256)

    def encode_move(self, move: MotionMove) -> tuple[Frame, Frame]:
        """The two frames of a move (``MoveStart`` then its second frame).

        Raises
        ------
        MoveRangeError
            A value outside what the DBC carries.
        """
        move_id = self._move_id
        self._move_id = (move_id + 1) % 16
        if isinstance(move, VelocityMove):
            second = (MOVE_VELOCITY, {"MoveId": move_id,
                                      "OmegaTarget": self._raw("omega_target",
                                                               move.omega_target)})
        else:
            second = (MOVE_POSITION, {
                "MoveId": move_id,
                "ThetaTarget": self._raw("theta_target", move.theta_target),
                "OmegaMax": self._raw("omega_max", move.omega_max)})
        first = self._encode(MOVE_START, {"MoveId": move_id,
                                          "StartStep": _step_raw(move.start_step),
                                          "Alpha": self._raw("alpha", move.alpha)}, 16)
        return first, self._encode(second[0], second[1], 16)

    def quantise(self, move: MotionMove) -> MotionMove:
        """The move exactly as a receiver decodes it (values at the DBC's resolution)."""
        def q(key: str, value: float) -> float:
            return self._raw(key, value) * self._scale[key][0]

        _step_raw(move.start_step)
        if isinstance(move, VelocityMove):
            return VelocityMove(start_step=move.start_step, alpha=q("alpha", move.alpha),
                                omega_target=q("omega_target", move.omega_target))
        return PositionMoveCommand(start_step=move.start_step, alpha=q("alpha", move.alpha),
                                   theta_target=q("theta_target", move.theta_target),
                                   omega_max=q("omega_max", move.omega_max))

    def sync_frames(self, first_counter: int, min_ok: int = DEFAULT_MIN_OK) -> list[Frame]:
        """Frames that bring a receiver's E2E sequence check in step with a new sender.

        A sender that starts afresh (``hil move``, once per invocation) cannot know the last
        counter the drive accepted on each stream. Per stream it sends ``min_ok + 1`` frames
        that do nothing (``DriveControl`` Nop; a ``MoveStart`` and second frames whose
        ``MoveId`` pairs with nothing, dropped by :class:`MoveAssembler`) with consecutive
        counters from ``first_counter``: if the first lies within the receiver's forward
        window it is taken and the rest follow in sequence; otherwise it opens a candidate
        sequence that the receiver adopts at its ``min_ok``-th frame in a row
        (:mod:`hil.link.sequence`, ``[link] e2e_min_ok_to_valid`` of the drive). Either way
        the last one is taken and the sender's next frame is in sequence.
        """
        if min_ok < 1:
            raise ValueError(f"min_ok must be >= 1, got {min_ok!r}")
        frames: list[Frame] = []
        plan = ((DRIVE_CONTROL, 256, {"Command": 0, "StartStep": _IMMEDIATE_RAW}),
                (MOVE_START, 16, {"MoveId": 15, "StartStep": _IMMEDIATE_RAW, "Alpha": 1}),
                (MOVE_VELOCITY, 16, {"MoveId": 14, "OmegaTarget": 0}),
                (MOVE_POSITION, 16, {"MoveId": 14, "ThetaTarget": 0, "OmegaMax": 1}))
        for name, modulus, signals in plan:
            for i in range(min_ok + 1):
                counter = (first_counter + i) % modulus
                raw = self._m[name].encode({"CRC": 0, "Counter": counter, **signals},
                                           scaling=False, padding=False, strict=False)
                frames.append((self._ids[name], self.e2e[name].protect(raw)))
            self._set_counter(name, (first_counter + min_ok + 1) % modulus)
        self._move_id = 0
        return frames

    # ------------------------------------------------------------------ decode
    def decoders(self) -> dict[int, Callable[[int, bytes], tuple[str, int, MotionPayload]]]:
        """``{frame_id: decode(frame_id, data) -> (name, counter, payload)}``."""
        return {
            self._ids[DRIVE_CONTROL]: self._dec_control,
            self._ids[MOVE_START]: self._dec_start,
            self._ids[MOVE_VELOCITY]: self._dec_velocity,
            self._ids[MOVE_POSITION]: self._dec_position,
        }

    def _checked(self, name: str, frame_id: int, data: bytes) -> dict[str, Any]:
        msg = self._m[name]
        if len(data) != msg.length:
            raise DlcError(f"{name} ({frame_id:#05x}): {len(data)} bytes, expected "
                           f"{msg.length}", frame_id)
        if not self.e2e[name].check(data):
            raise CrcError(f"{name} ({frame_id:#05x}): E2E CRC mismatch", frame_id)
        raw: dict[str, Any] = msg.decode(data, decode_choices=False, scaling=False)
        return raw

    def _dec_control(self, frame_id: int, data: bytes) -> tuple[str, int, MotionPayload]:
        r = self._checked(DRIVE_CONTROL, frame_id, data)
        try:
            command = DriveCommand(r["Command"])
        except ValueError as exc:
            raise SignalValueError(f"DriveControl: {exc}", frame_id) from exc
        return DRIVE_CONTROL, r["Counter"], StateCommand(
            command=command, start_step=_step_value(r["StartStep"]))

    def _dec_start(self, frame_id: int, data: bytes) -> tuple[str, int, MotionPayload]:
        r = self._checked(MOVE_START, frame_id, data)
        if r["Alpha"] == 0:
            raise SignalValueError("MoveStart: Alpha 0", frame_id)
        return MOVE_START, r["Counter"], MoveStartFrame(
            move_id=r["MoveId"], start_step=_step_value(r["StartStep"]),
            alpha=r["Alpha"] * self._scale["alpha"][0])

    def _dec_velocity(self, frame_id: int, data: bytes) -> tuple[str, int, MotionPayload]:
        r = self._checked(MOVE_VELOCITY, frame_id, data)
        return MOVE_VELOCITY, r["Counter"], MoveVelocityFrame(
            move_id=r["MoveId"], omega_target=r["OmegaTarget"] * self._scale["omega_target"][0])

    def _dec_position(self, frame_id: int, data: bytes) -> tuple[str, int, MotionPayload]:
        r = self._checked(MOVE_POSITION, frame_id, data)
        if r["OmegaMax"] == 0:
            raise SignalValueError("MovePosition: OmegaMax 0", frame_id)
        return MOVE_POSITION, r["Counter"], MovePositionFrame(
            move_id=r["MoveId"], theta_target=r["ThetaTarget"] * self._scale["theta_target"][0],
            omega_max=r["OmegaMax"] * self._scale["omega_max"][0])


class MoveAssembler:
    """Pairs ``MoveStart`` with its second frame into a :data:`MotionMove`.

    A second frame whose ``MoveId`` does not match the pending ``MoveStart`` (or that
    comes without one) is dropped and counted in :attr:`mismatched`.
    """

    def __init__(self) -> None:
        self._pending: MoveStartFrame | None = None
        self.mismatched = 0

    def feed(self, payload: object) -> MotionMove | None:
        """Feed a decoded motion payload; the completed move, or None."""
        if isinstance(payload, MoveStartFrame):
            if self._pending is not None:
                self.mismatched += 1
            self._pending = payload
            return None
        if not isinstance(payload, MoveVelocityFrame | MovePositionFrame):
            return None
        start, self._pending = self._pending, None
        if start is None or start.move_id != payload.move_id:
            self.mismatched += 1
            return None
        if isinstance(payload, MoveVelocityFrame):
            return VelocityMove(start_step=start.start_step, omega_target=payload.omega_target,
                                alpha=start.alpha)
        return PositionMoveCommand(start_step=start.start_step,
                                   theta_target=payload.theta_target,
                                   omega_max=payload.omega_max, alpha=start.alpha)
