"""Link faults at the sender's edge: what a node puts on the bus for each frame it sends.

A :class:`StreamInjector` sits between a node's codec and its bus for one *stream*: the
frames of one or more CAN identifiers one node sends (the plant's measurements, the
firmware's commands, or any DBC message named as a target). For every frame the node
would send at its step ``k`` (simulated time ``k * period``) :meth:`StreamInjector.emit`
returns the frames that actually go out now: none (drop, silence; delayed or held for a
reorder), the frame, the frame twice (duplicate), the frame with a wrong CRC, with the
previous counter (stale_counter), followed by an old frame (replay), or frames released
from an earlier delay.

Everything is deterministic: ``every = N`` counts frames inside the fault's window;
``rate = p`` draws from a generator seeded by ``(seed, entry index)``. A lockstep run
and its offline twin therefore inject the same faults into the same frames.

Each injector owns a *shadow receiver*: a :class:`~hil.link.receiver.FrameReceiver` fed
with exactly what the sender emitted. Its counters are what the real receiver must count
because of the schedule alone (``injected``); whatever the real receiver counts beyond
them is ``unexplained`` (the bus, the machine, a bug).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.faults.schedule import COMMAND_TARGET, MEASUREMENT_TARGET, FaultKind
from hil.link.codec import (
    BENCH_CONTROL,
    FIRMWARE_HEARTBEAT,
    GATE_COMMAND,
    MEASUREMENT,
    PLANT_HEARTBEAT,
    PWM_COMMAND,
    TELEMETRY_POSITION,
    TELEMETRY_SPEED,
    TELEMETRY_STEP,
    TRUTH_CURRENT,
    TRUTH_POSITION,
)
from hil.link.e2e import E2eProfile2, E2eProfile5
from hil.link.receiver import FrameReceiver
from hil.link.sequence import DEFAULT_RESYNC_SILENCE

if TYPE_CHECKING:
    from hil.faults.schedule import FaultEntry, FaultSchedule
    from hil.link.codec import Codec, Frame

PLANT_SENDS = (MEASUREMENT, PLANT_HEARTBEAT, TRUTH_POSITION, TRUTH_CURRENT, BENCH_CONTROL)
"""DBC messages the plant node sends."""
FIRMWARE_SENDS = (GATE_COMMAND, PWM_COMMAND, FIRMWARE_HEARTBEAT, TELEMETRY_POSITION,
                  TELEMETRY_SPEED, TELEMETRY_STEP)
"""DBC messages the firmware node sends."""

STEPS_KEPT = 1000
"""Affected sender steps an entry record lists (the count goes on)."""
HISTORY = 256
"""Frames of its stream an injector remembers (for replay)."""

_BUS_ONLY_KINDS = (FaultKind.BABBLE,)


def target_messages(target: str, *, pwm: bool) -> tuple[str, ...]:
    """DBC message names a link target means (``command`` = Gate or Pwm command)."""
    if target == MEASUREMENT_TARGET:
        return (MEASUREMENT,)
    if target == COMMAND_TARGET:
        return (PWM_COMMAND,) if pwm else (GATE_COMMAND,)
    return (target,)


def sender_of(message: str) -> str:
    """``"plant"`` or ``"firmware"``: which node sends ``message``."""
    return "plant" if message in PLANT_SENDS else "firmware"


def oldest_fit(answered: int, echo: int) -> int:
    """The measurement a command echoing the 8-bit counter ``echo`` answers, when
    ``answered`` is the newest one answered so far: the oldest after it that ``echo``
    fits. A firmware answers its measurements in order, so this stays exact however late
    its answers come (the newest fit would take an answer more than 256 periods late
    for one 256 periods newer).

    >>> oldest_fit(299, 300 & 0xFF), oldest_fit(-1, 0), oldest_fit(10, 13)
    (300, 0, 13)
    """
    return answered + 1 + ((echo - answered - 1) & 0xFF)


@dataclass(slots=True)
class EntryRecord:
    """What one scheduled link fault did at this sender."""

    index: int
    frames_affected: int = 0
    first_step: int = -1
    last_step: int = -1
    steps: list[int] = field(default_factory=list)
    """Sender steps of the first :data:`STEPS_KEPT` frames it affected."""

    def hit(self, k: int) -> None:
        """Count one affected frame at sender step ``k``."""
        self.frames_affected += 1
        self.place(k)

    def place(self, k: int) -> None:
        """Place an affected frame (counted already) at step ``k``."""
        if self.first_step < 0:
            self.first_step = k
        self.last_step = k
        if len(self.steps) < STEPS_KEPT:
            self.steps.append(k)


@dataclass(slots=True)
class _Active:
    entry: FaultEntry
    record: EntryRecord
    rng: np.random.Generator | None
    seen: int = 0
    silence: bool = False


@dataclass(slots=True)
class StreamInjector:
    """Sender-side link faults on the frames of ``frame_ids``.

    Parameters
    ----------
    entries : sequence of (schedule index, FaultEntry)
        The link faults acting on this stream.
    codec : Codec
        The sender's codec (E2E profiles of its identifiers).
    frame_ids : set of int
        Identifiers of the stream.
    period : float
        Simulated seconds per sender step (the control period).
    seed : int
        Scenario seed (``rate`` faults draw from ``(seed, index)``).

    Examples
    --------
    >>> from firmware_model.signals import Measurement
    >>> from hil.faults.schedule import parse_cli_fault
    >>> from hil.link.codec import Codec
    >>> codec = Codec()
    >>> inj = StreamInjector.build([(0, parse_cli_fault("drop@0:every=2"))], codec,
    ...                            {codec.frame_ids["Measurement"]}, 25e-6, 1)
    >>> [len(inj.emit(k, codec.encode_measurement(Measurement(k, 0, 0, 0)))) for k in range(4)]
    [1, 0, 1, 0]
    >>> inj.shadow.stats.lost  # what the receiver must count: the gap before frame 2
    1
    """

    codec: Codec
    frame_ids: frozenset[int]
    period: float
    active: list[_Active] = field(default_factory=list)
    shadow: FrameReceiver | None = None
    held: list[tuple[int, Frame]] = field(default_factory=list)
    """Delayed frames: (due step, frame), in send order."""
    reorder_hold: Frame | None = None
    history: deque[Frame] = field(default_factory=lambda: deque(maxlen=HISTORY))
    last_counter: dict[int, int] = field(default_factory=dict)

    @classmethod
    def build(cls, entries: list[tuple[int, FaultEntry]], codec: Codec,
              frame_ids: set[int], period: float, seed: int) -> StreamInjector:
        """An injector for ``entries`` (link kinds other than babble)."""
        inj = cls(codec=codec, frame_ids=frozenset(frame_ids), period=period)
        for index, entry in entries:
            rng = None
            if entry.kind is FaultKind.DROP and entry.param("rate") is not None:
                rng = np.random.default_rng([seed & 0xFFFF_FFFF, index])
            inj.active.append(_Active(entry=entry, record=EntryRecord(index=index), rng=rng,
                                      silence=entry.kind is FaultKind.SILENCE))
        # the receiver's resync silence rule, on the sender's clock (its step)
        inj.shadow = FrameReceiver(codec, period_s=period, silence=DEFAULT_RESYNC_SILENCE)
        return inj

    @property
    def records(self) -> list[EntryRecord]:
        """Per-entry records, in schedule order."""
        return [a.record for a in self.active]

    # ------------------------------------------------------------- frame edits
    def _profile(self, frame_id: int) -> E2eProfile5 | E2eProfile2 | None:
        name = self.codec.names.get(frame_id)
        return self.codec.e2e.get(name) if name is not None else None

    def _corrupt(self, frame: Frame) -> Frame:
        fid, data = frame
        raw = bytearray(data)
        raw[0] ^= 0xFF  # the CRC byte (profile 5: low byte; profile 2: the CRC-8)
        return fid, bytes(raw)

    def _with_counter(self, frame: Frame, counter: int) -> Frame:
        fid, data = frame
        profile = self._profile(fid)
        raw = bytearray(data)
        if isinstance(profile, E2eProfile5):
            raw[2] = counter & 0xFF
            return fid, profile.protect(raw)
        if isinstance(profile, E2eProfile2):
            raw[1] = (raw[1] & 0xF0) | (counter & 0x0F)
            return fid, profile.protect(raw)
        return frame  # no counter in an unprotected frame: nothing to make stale

    def _counter(self, frame: Frame) -> int | None:
        profile = self._profile(frame[0])
        if profile is None:
            return None
        return profile.counter(frame[1])

    # -------------------------------------------------------------------- emit
    def emit(self, k: int, frame: Frame) -> list[Frame]:
        """The frames to send now for ``frame`` at sender step ``k`` (see the module doc)."""
        t = k * self.period
        out: list[Frame] = []
        if self.held:
            delaying = any(a.entry.kind is FaultKind.DELAY and a.entry.active(t)
                           for a in self.active)
            keep: list[tuple[int, Frame]] = []
            for due, f in self.held:
                if due <= k or not delaying:  # a delay window that ends flushes in order
                    out.append(f)
                else:
                    keep.append((due, f))
            self.held = keep
        current: list[Frame] = [frame]
        replays: list[Frame] = []
        original = frame
        for a in self.active:
            e = a.entry
            if not e.active(t) or not current:
                continue
            kind = e.kind
            if a.silence:
                a.record.hit(k)
                current = []
                continue
            a.seen += 1
            if kind is FaultKind.DROP:
                if a.rng is not None:
                    hit = bool(a.rng.random() < e.param("rate"))
                else:
                    every = e.param("every")
                    hit = a.seen % every == 0
                if hit:
                    a.record.hit(k)
                    current = []
                continue
            every = e.param("every")
            if a.seen % every != 0:
                continue
            a.record.hit(k)
            if kind is FaultKind.DUPLICATE:
                current = [*current, current[-1]]
            elif kind is FaultKind.CORRUPT_CRC:
                current = [self._corrupt(f) for f in current]
            elif kind is FaultKind.STALE_COUNTER:
                last = self.last_counter.get(frame[0])
                if last is not None:
                    current = [self._with_counter(f, last) for f in current]
            elif kind is FaultKind.REPLAY:
                age = e.param("age")
                if len(self.history) >= age:
                    replays.append(self.history[-age])
            elif kind is FaultKind.DELAY:
                self.held.extend((k + e.param("periods"), f) for f in current)
                current = []
            elif kind is FaultKind.REORDER:
                if self.reorder_hold is None:
                    self.reorder_hold = current[-1]
                    current = current[:-1]
        counter = self._counter(original)
        if counter is not None:
            self.last_counter[original[0]] = counter
        self.history.append(original)
        out.extend(current)
        if self.reorder_hold is not None and current:
            out.append(self.reorder_hold)  # the held frame goes out after its successor
            self.reorder_hold = None
        out.extend(replays)
        shadow = self.shadow
        if shadow is not None:
            for fid, data in out:
                shadow.handle(fid, data, t)
        return out

    def flush(self, k: int) -> list[Frame]:
        """Frames still held at the end of a run (sent then, late)."""
        out = [f for _, f in self.held]
        self.held = []
        if self.reorder_hold is not None:
            out.append(self.reorder_hold)
            self.reorder_hold = None
        shadow = self.shadow
        if shadow is not None:
            for fid, data in out:
                shadow.handle(fid, data, k * self.period)
        return out

    def injected(self) -> dict[str, int]:
        """Receiver counters the schedule alone causes (from the shadow receiver)."""
        if self.shadow is None:
            return dict.fromkeys(("lost", "duplicate", "out_of_order", "corrupt"), 0)
        s = self.shadow.stats
        return {"lost": s.lost, "duplicate": s.duplicate, "out_of_order": s.out_of_order,
                "corrupt": s.corrupt}


@dataclass(slots=True)
class NodeInjectors:
    """The link-fault injectors of one sending node, by DBC message name."""

    streams: dict[str, StreamInjector] = field(default_factory=dict)
    silence: StreamInjector | None = None
    """The node's own silence faults: applied to every frame it sends."""
    others: FrameReceiver | None = None
    """Shadow receiver of the node's other frames (heartbeats, motion frames) while it has
    silence faults: the counter gaps a silence leaves in them are injected too."""

    def __bool__(self) -> bool:
        return bool(self.streams) or self.silence is not None

    def emit(self, name: str, k: int, frame: Frame) -> list[Frame]:
        """Frames to send for ``frame`` (message ``name``) at sender step ``k``."""
        inj = self.streams.get(name)
        if inj is not None:  # a node's silence is one of its main stream's entries
            return inj.emit(k, frame)
        if name != BENCH_CONTROL and self.silent(k):  # the bench's STOP still gets through
            return []
        if self.others is not None:
            self.others.handle(frame[0], frame[1], 0.0)
        return [frame]

    def silent(self, k: int) -> bool:
        """True while a silence fault of this node is active at step ``k``."""
        sil = self.silence
        if sil is None:
            return False
        t = k * sil.period
        return any(a.entry.active(t) for a in sil.active)

    def records(self) -> list[EntryRecord]:
        """Per-entry records of every stream of this node (one per schedule entry)."""
        by_index: dict[int, EntryRecord] = {}
        for inj in self.streams.values():
            for r in inj.records:
                old = by_index.get(r.index)
                if old is None or r.frames_affected > old.frames_affected:
                    by_index[r.index] = r
        return [by_index[i] for i in sorted(by_index)]

    def injected(self) -> dict[str, int]:
        """Sum of the shadow receivers' counters (what the peer must count)."""
        total = dict.fromkeys(("lost", "duplicate", "out_of_order", "corrupt"), 0)
        for inj in self.streams.values():
            for key, value in inj.injected().items():
                total[key] += value
        if self.others is not None:
            s = self.others.stats
            total["lost"] += s.lost
            total["out_of_order"] += s.out_of_order  # a silence longer than the E2E window
        return total

    def as_dict(self, period: float) -> dict[str, Any]:
        """JSON form (per-entry records and injected counters)."""
        return {
            "entries": [
                {"index": r.index, "frames_affected": r.frames_affected,
                 "first_injected_s": None if r.first_step < 0 else r.first_step * period,
                 "last_injected_s": None if r.last_step < 0 else r.last_step * period,
                 "steps": r.steps}
                for r in self.records()],
            "injected": self.injected(),
        }


def node_injectors(schedule: FaultSchedule, codec: Codec, node: str, *, pwm: bool,
                   period: float, seed: int) -> NodeInjectors:
    """Build the injectors of ``node`` (``"plant"`` or ``"firmware"``) from a schedule.

    Babble is not a sender fault (a third node on the bus sends it) and is left out.
    """
    by_message: dict[str, list[tuple[int, FaultEntry]]] = {}
    silence: list[tuple[int, FaultEntry]] = []
    for index, entry in enumerate(schedule.entries):
        if entry.kind.fault_class.value != "link" or entry.kind in _BUS_ONLY_KINDS:
            continue
        if entry.kind is FaultKind.SILENCE:
            who = "plant" if entry.target == MEASUREMENT_TARGET else "firmware"
            if who == node:
                silence.append((index, entry))
                main = (MEASUREMENT if node == "plant"
                        else (PWM_COMMAND if pwm else GATE_COMMAND))
                by_message.setdefault(main, []).append((index, entry))
            continue
        for name in target_messages(entry.target, pwm=pwm):
            if sender_of(name) == node:
                by_message.setdefault(name, []).append((index, entry))
    out = NodeInjectors()
    for name, entries in by_message.items():
        out.streams[name] = StreamInjector.build(entries, codec, {codec.frame_ids[name]},
                                                 period, seed)
    if silence:
        out.silence = StreamInjector.build(silence, codec, set(), period, seed)
        out.silence.shadow = None
        out.others = FrameReceiver(codec)
    return out


def unexplained(counted: dict[str, int], injected: dict[str, int]) -> dict[str, int]:
    """Receiver counts beyond what the schedule injected (never negative)."""
    return {key: max(0, int(counted.get(key, 0)) - int(injected.get(key, 0)))
            for key in ("lost", "duplicate", "out_of_order", "corrupt")}


@dataclass(slots=True)
class Detector:
    """What a receiving node noticed, with its simulated time: the first anomalies.

    ``observe`` is called for every frame of a counted stream the node received, with the
    receiver's verdict (``None`` = rejected: CRC, DLC, value, repeated or old counter). A
    forward counter jump of an accepted frame is a ``lost`` event.
    """

    codec: Codec
    events: list[tuple[float, str, str]] = field(default_factory=list)
    limit: int = 1000
    period: float = 0.0
    """Control period, s (:meth:`command_time`)."""
    _last: dict[int, int] = field(default_factory=dict)
    _last_echo: int = -1

    def command_time(self, k: int, echo: int | None) -> float:
        """The plant's time stamp of a received command frame: the simulated time of the
        measurement it answers (``echo``, the 8-bit counter it echoes; newest sent: ``k``),
        or for a rejected frame, of the one after the last good answer. Unlike the plant's
        tick, this does not drift when an overloaded plant falls behind the wall clock.
        The answered measurement is the oldest after the last good answer that ``echo``
        fits, as the real-time plant takes it (answers come in order, however late)."""
        if echo is not None:
            idx = oldest_fit(self._last_echo, echo)
            if idx > k:  # fits no measurement sent since: the newest it can answer
                idx = k - ((k - echo) & 0xFF)
            self._last_echo = max(self._last_echo, idx)
            return idx * self.period
        return (self._last_echo + 1) * self.period

    def observe(self, frame_id: int, accepted_counter: int | None, rejected: bool,
                t: float) -> None:
        """One received frame: its counter when accepted, or ``rejected``."""
        name = self.codec.names.get(frame_id)
        if name is None or name not in _COUNTED:
            return
        if rejected:
            self._event(t, "rejected", name)
            return
        if accepted_counter is None:
            return
        last = self._last.get(frame_id)
        self._last[frame_id] = accepted_counter
        if last is not None and (accepted_counter - last) % _COUNTED[name] > 1:
            self._event(t, "lost", name)

    def _event(self, t: float, what: str, name: str) -> None:
        if len(self.events) < self.limit:
            self.events.append((t, what, name))

    def first_after(self, t: float, names: tuple[str, ...]) -> tuple[float, str, str] | None:
        """The first event at or after ``t`` on one of ``names``."""
        for ev in self.events:
            if ev[0] >= t - 1e-12 and ev[2] in names:
                return ev
        return None

    def as_list(self) -> list[dict[str, Any]]:
        """JSON form."""
        return [{"t_s": t, "event": what, "message": name} for t, what, name in self.events]


_COUNTED = {MEASUREMENT: 256, GATE_COMMAND: 256, PWM_COMMAND: 16, BENCH_CONTROL: 256}
