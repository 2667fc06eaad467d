"""Receiving side of the link: decode, check counters, count and drop bad frames.

:class:`FrameReceiver` wraps a :class:`~hil.link.codec.Codec` with one
:class:`~hil.link.sequence.SequenceChecker` (AUTOSAR E2E profile check and receiver state
machine) per E2E-protected stream: ``Measurement``, ``GateCommand``, ``PwmCommand``,
``BenchControl`` and both heartbeats. Its :meth:`handle` is the bus-free seam (canopen
``Network.notify`` style): it never raises for a bad frame; it counts it (unknown id,
wrong DLC, bad CRC, bad value, repeated, wrong sequence, synchronising, lost) and returns
``None`` so the process keeps running. Only frames the state machine takes are returned:
a heartbeat or bench command with a bad CRC or out of sequence is never believed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from hil.link.codec import (
    BENCH_CONTROL,
    FIRMWARE_HEARTBEAT,
    GATE_COMMAND,
    MEASUREMENT,
    PLANT_HEARTBEAT,
    PWM_COMMAND,
)
from hil.link.errors import CrcError, DlcError, FrameError, SignalValueError, UnknownIdError
from hil.link.motion import DRIVE_CONTROL, MOVE_POSITION, MOVE_START, MOVE_VELOCITY
from hil.link.sequence import SeqStatus, SequenceChecker, SequenceStats

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping

    import can

    from hil.link.codec import Codec
    from hil.link.frames import DecodedFrame

COUNTER_MODULI: Mapping[str, int] = {
    MEASUREMENT: 256,
    GATE_COMMAND: 256,
    PWM_COMMAND: 16,
    BENCH_CONTROL: 256,
    PLANT_HEARTBEAT: 256,
    FIRMWARE_HEARTBEAT: 256,
    DRIVE_CONTROL: 256,
    MOVE_START: 16,
    MOVE_VELOCITY: 16,
    MOVE_POSITION: 16,
}
"""Streams whose counter is checked, and the counter range of each."""


@dataclass(frozen=True, slots=True, kw_only=True)
class LinkStats:
    """What a receiver has seen.

    ``corrupt`` = ``dlc_errors + crc_errors + value_errors`` (frames with a known id that
    could not be used); ``frames`` counts accepted frames per DBC message name.
    """

    received: int
    accepted: int
    unknown_id: int
    dlc_errors: int
    crc_errors: int
    value_errors: int
    error_frames: int
    lost: int
    duplicate: int
    out_of_order: int
    sync: int
    resyncs: int
    frames: Mapping[str, int]
    streams: Mapping[str, SequenceStats]
    second_sender: Mapping[str, int]
    """Frames received on the node's own identifiers (it never hears itself: another
    sender uses them), per DBC message name."""

    @property
    def corrupt(self) -> int:
        """Frames with a known id rejected by DLC, CRC or value checks."""
        return self.dlc_errors + self.crc_errors + self.value_errors


class FrameReceiver:
    """Decode received frames for one node id, count and drop the bad ones.

    Parameters
    ----------
    codec : Codec
        The node's codec (its node id selects which identifiers are ours).
    max_delta : int, optional
        ``[link] e2e_max_delta_counter`` of every stream (see :class:`SequenceChecker`).
    min_ok : int, optional
        ``[link] e2e_min_ok_to_valid`` of every stream.
    period_s : float, optional
        The control period: the receiver's clock (the ``at`` of :meth:`handle`, seconds)
        is counted in these periods for the resync rule.
    silence : int, optional
        ``[link] resync_silence_periods``: periods a stream must have been silent before a
        new counter sequence is adopted (needs ``period_s``). None (the default, for the
        tools that only watch a bus): adopted after ``min_ok`` frames.
    strict : tuple of str, optional
        Streams that lose no frame (a clean lockstep run's measurements): only the next
        counter is taken (``max_delta`` 1), so a replayed counter a few ahead is not.
    paced : bool, optional
        Real time: a forward jump needs the time the lost frames took
        (:class:`~hil.link.sequence.SequenceChecker` ``paced``).
    first : mapping of str to int, optional
        Per stream, the only counter taken as its first frame (``first``).
    own : tuple of str, optional
        The DBC messages this node sends: one received on their ids came from a second
        sender; it is counted per name (:attr:`LinkStats.second_sender`), never used.

    Examples
    --------
    >>> from firmware_model.signals import Measurement
    >>> from hil.link.codec import Codec
    >>> codec = Codec()
    >>> rx = FrameReceiver(codec)
    >>> fid, data = codec.encode_measurement(Measurement(1, 0, 0, 0))
    >>> rx.handle(fid, data, 0.0).payload.counter
    1
    >>> rx.handle(fid, data, 0.0) is None  # duplicate
    True
    >>> rx.handle(fid, bytes(8), 0.0) is None  # bad CRC
    True
    >>> s = rx.stats
    >>> s.accepted, s.duplicate, s.crc_errors
    (1, 1, 1)
    """

    def __init__(self, codec: Codec, *, max_delta: int | None = None,
                 min_ok: int | None = None, period_s: float | None = None,
                 silence: int | None = None, strict: tuple[str, ...] = (),
                 paced: bool = False, first: Mapping[str, int] | None = None,
                 own: tuple[str, ...] = ()) -> None:
        self.codec = codec
        if silence is not None and (period_s is None or not period_s > 0.0):
            raise ValueError("a resync silence needs the receiver's period_s > 0")
        self._per_s = 1.0 / period_s if period_s else 0.0
        self.sequences: dict[str, SequenceChecker] = {
            name: SequenceChecker(mod, max_delta=1 if name in strict else max_delta,
                                  min_ok=min_ok, paced=paced,
                                  first=None if first is None else first.get(name),
                                  silence=None if silence is None else float(silence))
            for name, mod in COUNTER_MODULI.items()
        }
        self.plausible: dict[int, Callable[[DecodedFrame], bool]] = {}
        """Per frame id, a check of a decoded frame's content before its counter is: a
        frame that fails it came from another sender (counted out of order; the stream's
        reference untouched). E.g. the lockstep plant takes only the command answering
        the measurement it just sent."""
        self.repeated: dict[int, Callable[[DecodedFrame], None]] = {}
        """Per frame id, told of each frame with a good CRC the counter check dropped as
        a repeat of the counter last taken (``duplicate``, still counted there): the
        lockstep firmware compares it with the measurement it answered
        (:class:`~hil.runtime.firmware_node.FirmwareNode`)."""
        self._by_id: dict[int, SequenceChecker] = {
            codec.frame_ids[name]: seq for name, seq in self.sequences.items()
        }
        self._frames: dict[str, int] = dict.fromkeys(codec.frame_ids, 0)
        self._own = {codec.frame_ids[name]: name for name in own}
        self._second: dict[str, int] = {}
        self._echo: dict[tuple[int, bytes], int] = {}
        """Frames this node sent on a bus that delivers them back to it (udp_multicast),
        each awaiting its echo (:meth:`expect_echo`): an own frame that matches one is this
        node's, not a second sender's."""
        self._received = 0
        self._unknown = 0
        self._dlc = 0
        self._crc = 0
        self._value = 0
        self._error_frames = 0

    def handle(
        self, frame_id: int, data: bytes | bytearray, timestamp: float,
        at: float | None = None,
    ) -> DecodedFrame | None:
        """Decode and check one frame; ``None`` when it was dropped (and counted).

        ``at`` is the receiver's own clock in seconds (its silence rule's time base);
        default: ``timestamp``.
        """
        self._received += 1
        own = self._own.get(frame_id)
        if own is not None:
            key = (frame_id, bytes(data))
            pending = self._echo.get(key, 0)
            if pending:  # this node's own frame, delivered back by the bus
                if pending == 1:
                    del self._echo[key]
                else:
                    self._echo[key] = pending - 1
                self._received -= 1
                return None
            self._second[own] = self._second.get(own, 0) + 1
            return None
        try:
            frame = self.codec.decode(frame_id, data, timestamp)
        except UnknownIdError:
            self._unknown += 1
            return None
        except FrameError as exc:
            if isinstance(exc, DlcError):
                self._dlc += 1
            elif isinstance(exc, CrcError):
                self._crc += 1
            elif isinstance(exc, SignalValueError):
                self._value += 1
            seq = self._by_id.get(frame_id)
            if seq is not None:
                seq.count_corrupt()
            return None
        seq = self._by_id.get(frame_id)
        check = self.plausible.get(frame_id)
        if check is not None and not check(frame):
            if seq is not None:
                if frame.counter is not None and seq.last == frame.counter % seq.modulus:
                    seq.check(frame.counter)  # a repeated frame stays a duplicate
                    self._repeated(frame_id, frame)
                else:
                    seq.count_foreign()
            return None
        if seq is not None and frame.counter is not None:
            now = (timestamp if at is None else at) * self._per_s
            status = seq.check(frame.counter, now)
            if not status.accepted:
                if status is SeqStatus.DUPLICATE:
                    self._repeated(frame_id, frame)
                return None
        self._frames[frame.name] += 1
        return frame

    def _repeated(self, frame_id: int, frame: DecodedFrame) -> None:
        hook = self.repeated.get(frame_id)
        if hook is not None:
            hook(frame)

    def expect_echo(self, frame_id: int, data: bytes | bytearray) -> None:
        """This node sent ``(frame_id, data)`` on a bus that delivers a sender's frames back
        to it (udp_multicast): its echo is then not counted as a second sender's frame."""
        key = (frame_id, bytes(data))
        self._echo[key] = self._echo.get(key, 0) + 1

    def handle_message(self, msg: can.Message, at: float | None = None) -> DecodedFrame | None:
        """:meth:`handle` for a python-can message (error, remote and extended frames dropped)."""
        if msg.is_error_frame:
            self._received += 1
            self._error_frames += 1
            return None
        if msg.is_extended_id or msg.is_remote_frame:
            self._received += 1
            self._unknown += 1
            return None
        return self.handle(msg.arbitration_id, msg.data, msg.timestamp, at)

    def resync(self) -> None:
        """Forget every stream's last counter (after a bench reset)."""
        for seq in self.sequences.values():
            seq.resync()

    @property
    def stats(self) -> LinkStats:
        """A snapshot of all counters."""
        streams = {name: seq.stats for name, seq in self.sequences.items()}
        return LinkStats(
            received=self._received,
            accepted=sum(self._frames.values()),
            unknown_id=self._unknown,
            dlc_errors=self._dlc,
            crc_errors=self._crc,
            value_errors=self._value,
            error_frames=self._error_frames,
            lost=sum(s.lost for s in streams.values()),
            duplicate=sum(s.duplicate for s in streams.values()),
            out_of_order=sum(s.out_of_order for s in streams.values()),
            sync=sum(s.sync for s in streams.values()),
            resyncs=sum(s.resyncs for s in streams.values()),
            frames=dict(self._frames),
            streams=streams,
            second_sender=dict(self._second),
        )
