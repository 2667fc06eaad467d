"""A third node on the bus for the real-time-only link faults: ``babble`` floods one
identifier at a wall-clock rate while its window of simulated time is open.

It runs in the orchestrator (``hil bench --mode realtime``) on its own bus connection, once
the first measurement is on the bus (simulated time 0 = that moment; simulated seconds are
``time_scale`` wall seconds). It sends at most ``rate_hz`` frames per wall second, paced by
absolute deadlines, and counts what the nodes' receivers must count because of it: both
nodes receive every frame of their node id, so each flood frame is rejected twice (a copy
of a node's receiver fed with the flood says how: corrupt, unknown, ...).

Its records place each flood frame where the bench's monitor read it on the bus: at the
plant step of the last measurement before it (:meth:`BabbleNode.observe`, the 8-bit
counters unwrapped in bus order), where the receivers' events place it too. Neither a
monitor that reads late nor the plant's own drops, silences, duplicates or replays move
that step.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.faults.schedule import FaultKind
from hil.link.bus import make_message
from hil.link.faults import EntryRecord, target_messages
from hil.link.receiver import FrameReceiver

if TYPE_CHECKING:
    import can

    from hil.config import BenchConfig
    from hil.link.codec import Codec
    from hil.link.frames import DecodedFrame

logger = logging.getLogger(__name__)

RECEIVING_NODES = 2
"""Plant and firmware both receive (and reject) every flood frame."""


class BabbleNode:
    """Floods identifiers per the schedule's ``babble`` entries (a thread).

    Parameters
    ----------
    config : BenchConfig
        Schedule, time scale, seed (random payloads).
    bus : can.BusABC
        Its own connection (injected; shut down by the caller).
    codec : Codec
        For the identifiers and the shadow receiver.
    """

    def __init__(self, config: BenchConfig, bus: can.BusABC, codec: Codec) -> None:
        self.config = config
        self.bus = bus
        self.codec = codec
        pwm = config.firmware.kind.value == "foc"
        self.entries = [(i, e) for i, e in enumerate(config.faults.entries)
                        if e.kind is FaultKind.BABBLE]
        self.ids = {i: codec.frame_ids[target_messages(e.target, pwm=pwm)[0]]
                    for i, e in self.entries}
        self.records = {i: EntryRecord(index=i) for i, _ in self.entries}
        self.shadow = FrameReceiver(codec)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._rng = np.random.default_rng([config.scenario.seed & 0xFFFF_FFFF, 0xBAB])
        self.errors = 0
        self.plant_step = 0
        """The step of the last plant measurement the monitor read (:meth:`observe`): what a
        flood frame read after it is recorded at. The flood keeps its windows by its own
        clock (wall time / time_scale from :meth:`start`), which host stalls move away from
        the plant's; the receivers' events carry the plant's steps, so the records must too."""
        self._meas_id = codec.frame_ids["Measurement"]
        self._last_counter = -1
        self._pending: dict[tuple[int, bytes], deque[int]] = {}
        """Flood frames sent and not read back by the monitor yet: entry index, by frame."""

    def __bool__(self) -> bool:
        return bool(self.entries)

    def start(self) -> None:
        """Start flooding now (simulated time 0 = now)."""
        self._thread = threading.Thread(target=self._run, name="babble", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop and wait for the thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)

    def _run(self) -> None:
        scale = self.config.timing.time_scale
        t0 = time.perf_counter()
        next_due = {i: 0.0 for i, _ in self.entries}
        while not self._stop.is_set():
            now = time.perf_counter() - t0
            sim = now / scale
            wait = 0.01
            for i, e in self.entries:
                if not e.active(sim):
                    if sim < e.start_s:
                        wait = min(wait, (e.start_s - sim) * scale)
                    continue
                due = max(next_due[i], e.start_s * scale)
                if now >= due:
                    self._send(i, e.param("payload"))
                    next_due[i] = due + 1.0 / e.param("rate_hz")
                wait = min(wait, max(0.0, next_due[i] - now))
            self._stop.wait(wait)

    def observe(self, msg: can.Message, frame: DecodedFrame | None) -> bool:
        """One frame the bench's monitor read, in bus order, with what its receiver made of
        it (``None``: rejected): True for a flood frame (placed at :attr:`plant_step`); a
        plant measurement the receiver took moves :attr:`plant_step` on."""
        pending = self._pending.get((msg.arbitration_id, bytes(msg.data)))
        if pending:
            self.records[pending.popleft()].place(self.plant_step)
            return True
        counter = None if frame is None else frame.counter
        if counter is not None and msg.arbitration_id == self._meas_id:
            if self._last_counter < 0:
                self.plant_step = counter  # measurement k carries counter k mod 256
            else:
                delta = (counter - self._last_counter) & 0xFF
                if not 1 <= delta < 0x80:  # a repeat, a replay or a reordered frame
                    return False
                self.plant_step += delta
            self._last_counter = counter
        return False

    def _send(self, index: int, payload: str) -> None:
        """Send one flood frame; :meth:`observe` places it when the monitor reads it back."""
        fid = self.ids[index]
        length = self.codec.lengths[self.codec.names[fid]]
        data = (bytes(length) if payload == "zeros"
                else bytes(self._rng.integers(0, 256, length, dtype=np.uint8).tolist()))
        pending = self._pending.setdefault((fid, data), deque())
        pending.append(index)  # before it is on the bus: the monitor may read it at once
        try:
            self.bus.send(make_message(fid, data, fd=self.config.bus.fd))
        except Exception:  # the bus may be going down at the end of the run
            self.errors += 1
            pending.pop()
            return
        self.records[index].frames_affected += 1
        self.shadow.handle(fid, data, 0.0)

    def as_dict(self) -> dict[str, Any]:
        """JSON form, like a node's ``*_faults.json``."""
        period = self.config.control_period
        s = self.shadow.stats
        per_node = {"lost": s.lost, "duplicate": s.duplicate, "out_of_order": s.out_of_order,
                    "corrupt": s.corrupt}
        return {
            "entries": [
                {"index": r.index, "frames_affected": r.frames_affected,
                 "first_injected_s": None if r.first_step < 0 else r.first_step * period,
                 "last_injected_s": None if r.last_step < 0 else r.last_step * period}
                for r in self.records.values()],
            "injected": {k: v * RECEIVING_NODES for k, v in per_node.items()},
            "unknown_id": s.unknown_id * RECEIVING_NODES,
        }
