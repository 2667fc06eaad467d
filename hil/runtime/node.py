"""What the plant and firmware processes share: one bus connection with its codec,
receiver statistics and a heartbeat of its own."""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING

from firmware_model.signals import GateCommand, PwmCommand
from hil.config import LinkConfig
from hil.errors import TransportError
from hil.link.bus import make_message
from hil.link.codec import GATE_COMMAND, PWM_COMMAND
from hil.link.frames import Fault, Heartbeat, NodeRole, NodeState
from hil.link.receiver import FrameReceiver

if TYPE_CHECKING:
    from collections.abc import Callable

    import can

    from firmware_model.drive import DriveState
    from hil.link.codec import Codec
    from hil.link.faults import Detector, NodeInjectors
    from hil.link.frames import DecodedFrame

logger = logging.getLogger(__name__)

HEARTBEAT_PERIOD = 0.1
"""Seconds between heartbeats (10 Hz)."""



def echoes_own_frames(bus: can.BusABC) -> bool:
    """Whether ``bus`` delivers a sender's own frames back to it.

    python-can's udp_multicast does (its sockets loop multicast back so that processes on one
    host hear each other, and it has no ``receive_own_messages=False``); SocketCAN, the
    virtual bus and the embedded hub do not.
    """
    return any(c.__name__ == "UdpMulticastBus" for c in type(bus).__mro__)

class NodeLink:
    """A node's end of the bus: send encoded frames, receive checked ones, beat.

    The bus is injected (python-can ``BusABC``); the link never opens or closes it.
    ``link`` sets the E2E receiving (``[link]``; defaults when None); with ``period_s``
    (the control period) its receiver applies the resync silence rule on the node's own
    clock, :attr:`rx_at`; ``strict``, ``paced``, ``first`` and ``own`` as
    :class:`~hil.link.receiver.FrameReceiver` has them.
    """

    def __init__(
        self,
        bus: can.BusABC,
        codec: Codec,
        role: NodeRole,
        *,
        fd: bool = False,
        clock: Callable[[], float] = time.perf_counter,
        link: LinkConfig | None = None,
        period_s: float | None = None,
        strict: tuple[str, ...] = (),
        paced: bool = False,
        first: dict[str, int] | None = None,
        own: tuple[str, ...] = (),
    ) -> None:
        self.bus = bus
        self.codec = codec
        self.role = role
        self.fd = fd
        self.clock = clock
        lc = link or LinkConfig()
        self.receiver = FrameReceiver(
            codec, max_delta=lc.e2e_max_delta_counter, min_ok=lc.e2e_min_ok_to_valid,
            period_s=period_s, silence=lc.resync_silence_periods if period_s else None,
            strict=strict, paced=paced, first=first, own=own)
        self.echoes = echoes_own_frames(bus)
        """The bus delivers this node's frames back to it (udp_multicast): each one sent is
        announced to the receiver, which then does not take its echo for a second sender."""
        self.rx_at: Callable[[], float] | None = None
        """The node's own clock in simulated seconds, for the receiver's silence rule
        (lockstep: its step; real time: the wall clock over the time scale); None: the
        frames' time stamps."""
        self.state = NodeState.INIT
        self.faults = Fault.NONE
        self.drive_state: DriveState | None = None
        """The firmware's drive state, carried by its heartbeat (None for the plant)."""
        self._started = clock()
        self._next_beat = self._started
        self._beat_counter = 0
        self.sent = 0
        self.received = 0
        self.tap: Callable[[can.Message], None] | None = None
        """Sees every frame sent and received (a recording's ``write``)."""
        self.injectors: NodeInjectors | None = None
        """Link faults at this sender's edge (None: every frame goes out as encoded)."""
        self.tx_step = 0
        """The node's step (simulated time / period) the link faults are scheduled by."""
        self.last_sent: list[tuple[int, bytes]] = []
        """What the last :meth:`send` put on the bus (link faults may change it)."""
        self.detector: Detector | None = None
        """Records the first anomalies this node's receiver saw (fault runs)."""
        self.period = 0.0
        """Simulated seconds per :attr:`tx_step` (the detector's time stamps)."""
        self._command_ids = (frozenset((codec.frame_ids[GATE_COMMAND],
                                        codec.frame_ids[PWM_COMMAND]))
                             if role is NodeRole.PLANT else frozenset())
        self.rx_step_offset = 0
        """A frame received after step ``tx_step`` is stamped ``tx_step + offset`` (1 for the
        firmware: it receives measurement j + 1 after answering j)."""

    def send(self, frame: tuple[int, bytes]) -> None:
        """Send one encoded frame (through this node's link faults, when it has some);
        TransportError when the bus is lost."""
        injectors = self.injectors
        tap = self.tap
        try:
            if injectors is None:
                msg = make_message(frame[0], frame[1], fd=self.fd)
                if self.echoes:
                    self.receiver.expect_echo(frame[0], frame[1])
                self.bus.send(msg)
                self.sent += 1
                if tap is not None:
                    tap(msg)
                return
            name = self.codec.names.get(frame[0], "")
            frames = injectors.emit(name, self.tx_step, frame)
            for fid, data in frames:
                msg = make_message(fid, data, fd=self.fd)
                if self.echoes:
                    self.receiver.expect_echo(fid, data)
                self.bus.send(msg)
                if tap is not None:
                    tap(msg)
        except Exception as exc:  # python-can and its plug-ins raise their own types
            raise TransportError(f"bus lost while sending: {type(exc).__name__}: {exc}") from exc
        self.sent += len(frames)
        self.last_sent = frames

    def beat(self, now: float | None = None, *, force: bool = False) -> None:
        """Send a heartbeat if its period has passed (or at once with ``force``)."""
        now = self.clock() if now is None else now
        if not force and now < self._next_beat:
            return
        self._next_beat = now + HEARTBEAT_PERIOD
        hb = Heartbeat(role=self.role, state=self.state, faults=self.faults,
                       dbc_hash=self.codec.layout_hash & 0xFFFF,
                       counter=self._beat_counter, uptime=now - self._started,
                       drive_state=self.drive_state)
        self._beat_counter = (self._beat_counter + 1) & 0xFF
        self.send(self.codec.encode_heartbeat(hb))

    def receive(self, timeout: float) -> DecodedFrame | None:
        """Next good frame addressed to this node id, or None after ``timeout`` s.

        Raises TransportError when the bus is lost (a killed hub, a removed adapter).
        """
        try:
            msg = self.bus.recv(timeout)
        except Exception as exc:  # python-can and its plug-ins raise their own types
            raise TransportError(
                f"bus lost while receiving: {type(exc).__name__}: {exc}") from exc
        if msg is None:
            return None
        self.received += 1
        if self.tap is not None:
            self.tap(msg)
        frame = self.receiver.handle_message(msg, None if self.rx_at is None else self.rx_at())
        if self.detector is not None:
            self._detect(msg.arbitration_id, frame)
        return frame

    def _detect(self, frame_id: int, frame: DecodedFrame | None) -> None:
        detector = self.detector
        assert detector is not None
        if frame_id in self._command_ids:
            payload = None if frame is None else frame.payload
            echo = payload.counter if isinstance(payload, GateCommand | PwmCommand) else None
            t = detector.command_time(self.tx_step, echo)
        else:
            t = (self.tx_step + self.rx_step_offset) * self.period
        detector.observe(frame_id, None if frame is None else frame.counter, frame is None, t)

    def receive_message(self, timeout: float) -> tuple[can.Message | None,
                                                       DecodedFrame | None]:
        """Like :meth:`receive`, with the raw message (None, None after ``timeout`` s)."""
        try:
            msg = self.bus.recv(timeout)
        except Exception as exc:  # python-can and its plug-ins raise their own types
            raise TransportError(
                f"bus lost while receiving: {type(exc).__name__}: {exc}") from exc
        if msg is None:
            return None, None
        self.received += 1
        if self.tap is not None:
            self.tap(msg)
        frame = self.receiver.handle_message(msg, None if self.rx_at is None else self.rx_at())
        if self.detector is not None:
            self._detect(msg.arbitration_id, frame)
        return msg, frame

    def peer_heartbeat_ok(self, frame: DecodedFrame, peer: NodeRole) -> bool:
        """True for a heartbeat of ``peer`` with our DBC layout; faults when it differs."""
        hb = frame.payload
        if not isinstance(hb, Heartbeat) or hb.role is not peer:
            return False
        if hb.dbc_hash != self.codec.layout_hash & 0xFFFF:
            self.faults |= Fault.DBC_MISMATCH
            logger.error("%s heartbeat has DBC hash %#06x, ours is %#06x", peer.name,
                         hb.dbc_hash, self.codec.layout_hash & 0xFFFF)
            return False
        return True
