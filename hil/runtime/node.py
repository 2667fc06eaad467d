"""What the plant and firmware processes share: one bus connection with its codec,
receiver statistics and a heartbeat of its own."""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING

from hil.link.bus import make_message
from hil.link.frames import Fault, Heartbeat, NodeRole, NodeState
from hil.link.receiver import FrameReceiver

if TYPE_CHECKING:
    from collections.abc import Callable

    import can

    from firmware_model.drive import DriveState
    from hil.link.codec import Codec
    from hil.link.frames import DecodedFrame

logger = logging.getLogger(__name__)

HEARTBEAT_PERIOD = 0.1
"""Seconds between heartbeats (10 Hz)."""


class NodeLink:
    """A node's end of the bus: send encoded frames, receive checked ones, beat.

    The bus is injected (python-can ``BusABC``); the link never opens or closes it.
    """

    def __init__(
        self,
        bus: can.BusABC,
        codec: Codec,
        role: NodeRole,
        *,
        fd: bool = False,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.bus = bus
        self.codec = codec
        self.role = role
        self.fd = fd
        self.clock = clock
        self.receiver = FrameReceiver(codec)
        self.state = NodeState.INIT
        self.faults = Fault.NONE
        self.drive_state: DriveState | None = None
        """The firmware's drive state, carried by its heartbeat (None for the plant)."""
        self._started = clock()
        self._next_beat = self._started
        self._beat_counter = 0
        self.sent = 0

    def send(self, frame: tuple[int, bytes]) -> None:
        """Send one encoded frame."""
        self.bus.send(make_message(frame[0], frame[1], fd=self.fd))
        self.sent += 1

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
        """Next good frame addressed to this node id, or None after ``timeout`` s."""
        msg = self.bus.recv(timeout)
        if msg is None:
            return None
        return self.receiver.handle_message(msg)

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
