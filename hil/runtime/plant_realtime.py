"""The plant's real-time loop: tick k on the wall clock, measurement k out, the newest
command applied (:class:`RealtimeLoop`; the rules are in :mod:`hil.runtime.plant_node`'s
docstring).

What the loop applies when no fresh command came is :class:`~hil.runtime.link_twin.MissedPolicy`'s
rule, the one the lockstep plant and the offline twin apply; the watchdog is the wall
clock's: it counts the ticks the firmware had to answer in (:func:`watchdog_credit`).
"""

from __future__ import annotations

import logging
import time
from array import array
from typing import TYPE_CHECKING

from firmware_model.signals import GateCommand, PwmCommand
from hil.errors import TransportError
from hil.link.codec import GATE_COMMAND, PWM_COMMAND
from hil.link.faults import oldest_fit
from hil.link.frames import Fault, NodeState
from hil.plant.params import LatchCause
from hil.runtime.link_twin import MissedPolicy
from hil.runtime.rt import GcPause, apply_rt, node_settings
from hil.timing.hops import HOP_CYCLES, PLANT_COLUMNS, PLANT_HOPS, HopTrace
from hil.timing.pacer import Pacer

if TYPE_CHECKING:
    from firmware_model.signals import Measurement
    from hil.link.frames import DecodedFrame
    from hil.runtime.plant_node import PlantNode

logger = logging.getLogger(__name__)

ANSWERED_KEPT = 1_000_000
"""Ticks whose applied command's index a real-time fault run keeps (8 MB at most)."""

WATCHDOG_RING_TICKS = 65536
"""Real time: a silence of this many ticks trips the watchdog whatever their timing (the
plant keeps the watchdog's count for that many ticks back; 65 536 ticks are 11 minutes at a
10 ms period, far beyond any stall a run survives)."""

SENT_AT_KEPT = 512
"""Send times of unanswered measurements kept before the oldest (256 ticks back) go."""


def watchdog_credit(interval_s: float, period_s: float) -> float:
    """How much of a tick the firmware had to answer in, from the wall time since the
    previous tick: a whole one from half a period on, else the fraction of a period.

    >>> watchdog_credit(0.010, 0.010), watchdog_credit(0.006, 0.010)
    (1.0, 1.0)
    >>> round(watchdog_credit(0.0003, 0.010), 3)  # a tick of a catch-up burst
    0.03
    """
    if interval_s >= 0.5 * period_s:
        return 1.0
    return max(interval_s, 0.0) / period_s


class RealtimeLoop:
    """One real-time run of ``node`` over ``steps`` ticks (:meth:`run`).

    Between ticks the pacer polls the bus (:meth:`poll`): a command frame is taken when
    it answers a measurement this plant sent and has no answer for yet (:meth:`plausible`,
    a bound on the plant's own clock that a second sender cannot move) and offered to the
    :class:`MissedPolicy`; at tick k the policy's newest command is applied.
    """

    def __init__(self, node: PlantNode, steps: int) -> None:
        self.node = node
        self.steps = steps
        config = node.config
        cfg = config.timing
        self.pacer = Pacer(config.control_period * cfg.time_scale, spin=cfg.spin_us * 1e-6,
                           clock=node.clock, adaptive=cfg.adaptive_spin,
                           min_spin=min(20e-6, cfg.spin_us * 1e-6))
        self.watchdog_ticks = cfg.watchdog_ticks
        self.hold_ticks = round(config.safety.safe_hold_s / config.control_period)
        self.policy = MissedPolicy(node.emulator.idle_command(), config.safety.missed_command,
                                   cfg.watchdog_ticks, self.hold_ticks, steps,
                                   config.safety.hold_max_ticks)
        """The missed-command rule (its own step-count watchdog is not used here)."""
        self.credit = 0.0
        """The ticks the firmware had to answer in, summed from tick 0."""
        self.credit_ring = max(WATCHDOG_RING_TICKS, cfg.watchdog_ticks + 2)
        # ``credit`` at the last ticks (index k % credit_ring), raw doubles: no per-tick objects
        self.credit_at = array("d", bytes(8 * self.credit_ring))
        self.t_prev = 0.0
        self.sent_at: dict[int, float] = {}
        """Wall time each unanswered measurement went out (for the latency)."""
        self.last_sent = -1
        self.awaited = -1
        """The measurement index whose command the current wait still expects."""
        self.prev_sent = True
        self.stop_at = steps
        self.answered_at_trip: int | None = None
        self.hops = HopTrace(PLANT_COLUMNS, min(steps, HOP_CYCLES) if node.stats else 0)
        self.h_tick, self.h_sent, self.h_stamp, self.h_arrived = self.hops.columns

    def _echoed(self, counter: int) -> int:
        """The measurement an 8-bit echo ``counter`` answers: the oldest one not answered
        yet that it fits (above :attr:`last_sent` when it fits none).

        A firmware answers its measurements in order (:func:`hil.link.faults.oldest_fit`):
        a firmware more than 256 periods behind sends echoes that also fit a newer
        measurement, and the newest fit would count its answers as on time, its lag as lost
        frames and the answers that no longer fit as a second sender's (a real-time run on
        an overloaded machine).
        """
        return oldest_fit(self.policy.newest, counter)

    def plausible(self, frame: DecodedFrame) -> bool:
        """A command answers a measurement sent and not answered yet; any other came from
        another sender and never touches the command stream's E2E reference."""
        payload = frame.payload
        if not isinstance(payload, GateCommand | PwmCommand):
            return True
        return self._echoed(payload.counter) <= self.last_sent

    def awaiting(self) -> bool:
        """The command answering the previous measurement has not come yet (the pacer then
        polls for it to the deadline instead of spinning on the clock alone)."""
        return self.policy.newest < self.awaited

    def poll(self, timeout: float) -> None:
        """Receive one frame (up to ``timeout`` s): a command goes to the policy, any other
        frame to the node's peer checks."""
        node = self.node
        frame = node.link.receive(timeout)
        if frame is None:
            return
        payload = frame.payload
        if not isinstance(payload, GateCommand | PwmCommand):
            node.check_peer(frame)
            return
        arrived = node.clock()
        j = self._echoed(payload.counter)
        if j > self.last_sent or not self.policy.offer(j, payload):
            node.timing.stale_commands += 1
            return
        sent = self.sent_at.pop(j, None)
        if node.stats and sent is not None:
            node.timing.latency_us.append((arrived - sent) * 1e6)
            if j < self.hops.capacity:
                self.h_arrived[j] = arrived
                self.h_stamp[j] = frame.timestamp

    def _watchdog(self, k: int, t_tick: float, sent: bool) -> None:
        """Tick ``k``'s deadline check and the wall-clock watchdog."""
        node = self.node
        timing = node.timing
        newest = self.policy.newest
        if k > 0:
            self.credit += watchdog_credit(t_tick - self.t_prev, self.pacer.period)
        ring = self.credit_ring
        self.credit_at[k % ring] = self.credit
        self.t_prev = t_tick
        if k > 0 and newest < k - 1 and self.stop_at == self.steps:
            # a measurement dropped on purpose has no command that could be late
            if self.prev_sent or newest < k - 2:
                timing.deadline_misses += 1
                timing.deadline_miss_ticks.append(k)
                node.link.faults |= Fault.DEADLINE_MISS
            silent = k - 1 - newest
            # the time the firmware had since measurement newest + 1 went out
            if silent >= self.watchdog_ticks and (
                    silent >= ring - 1 or
                    self.credit - self.credit_at[(newest + 1) % ring]
                    >= self.watchdog_ticks - 0.5):
                node.trip(k)
                self.stop_at = k + self.hold_ticks  # the safe state's decay, then the end
                self.answered_at_trip = newest
        self.prev_sent = sent

    def _tick(self, k: int, meas_in: Measurement) -> Measurement:
        """Tick ``k``: measurement ``meas_in`` out, the command applied; the next
        measurement."""
        node = self.node
        link, emulator, timing, policy = node.link, node.emulator, node.timing, self.policy
        stats = node.stats
        self.awaited = k - 1
        late = self.pacer.wait(k, self.poll, self.awaiting)
        t_tick = node.clock()
        if stats:
            timing.tick.append(t_tick)
            timing.late_us.append(late * 1e6)
        node.send_due(k)
        sent = node.send_measurement(meas_in, k)
        if sent:
            self.sent_at[k] = t_sent = node.clock()
            if k < self.hops.capacity:
                self.h_tick[k] = t_tick
                self.h_sent[k] = t_sent
        self.last_sent = k
        self._watchdog(k, t_tick, sent)
        applied, safe_tick = policy.apply(k)
        if policy.missed_run:  # no fresh command for this tick
            timing.missed_ticks.append(k)
        if node.link_faults and len(node.answered) < ANSWERED_KEPT:
            node.answered.append(policy.applied_index)
        if k % node.truth_every == 0:
            node.send_truth(meas_in, applied)
        node.arm_due(k)
        meas = emulator.step(applied, safe_tick=safe_tick)
        node.show_latch()
        link.beat(t_tick)
        if stats:
            timing.busy_us.append((node.clock() - t_tick) * 1e6)
        if node.flush_due(k, t_tick):
            timing.last_answered = policy.newest
            node.flush(background=True)
        if len(self.sent_at) > SENT_AT_KEPT:
            for old in [i for i in self.sent_at if i < k - SENT_AT_KEPT // 2]:
                del self.sent_at[old]
        return meas

    def _bus_lost(self) -> None:
        """Cut off from the bus (the hub or the adapter gone): no command can come any
        more, so the safe state latches now (the watchdog would after watchdog_ticks) and
        its decay is stepped to the end of safe_hold_s (docs/design/safe_state.md)."""
        node = self.node
        emulator = node.emulator
        hold = self.hold_ticks
        left = min(self.stop_at - emulator.steps, hold) if emulator.latched else hold
        if not emulator.latched:
            emulator.latch(LatchCause.WATCHDOG)
            logger.error("bus lost at tick %d: safe state (%s) at once, stepped for "
                         "%d ticks", emulator.steps, node.config.safety.safe_state.value,
                         left)
        idle = self.policy.idle
        for _ in range(max(left, 0)):
            emulator.step(idle)

    def run(self) -> None:
        """Run the ticks (see :mod:`hil.runtime.plant_node`); raises what ended it early."""
        node = self.node
        link, emulator, timing = node.link, node.emulator, node.timing
        node.rt_report = apply_rt(node_settings(node.config.timing, "plant"))
        for name in (GATE_COMMAND, PWM_COMMAND):
            link.receiver.plausible[link.codec.frame_ids[name]] = self.plausible
        meas = emulator.start()
        gc_pause = GcPause()
        gc_pause.start()
        self.pacer.start()
        # the RUNNING heartbeat right at the schedule's start (after the collection above):
        # the firmware paces the measurement stream from it (SequenceChecker.pace_from)
        link.state = NodeState.RUNNING
        link.beat(force=True)
        cpu0 = time.process_time()
        t_first = node.clock()
        try:
            for k in range(self.steps):
                if k >= self.stop_at:
                    break
                meas = self._tick(k, meas)
        except TransportError:
            self._bus_lost()  # then the run ends as the transport error it is
            raise
        finally:
            timing.loop_wall_s = node.clock() - t_first
            gc_pause.stop()
            timing.loop_cpu_s = time.process_time() - cpu0
            # the newest command answered when the watchdog tripped (or at the end)
            timing.last_answered = (self.policy.newest if self.answered_at_trip is None
                                    else self.answered_at_trip)
            if node.stats and node.stream is not None:
                self.hops.save(node.stream.status_path.parent / PLANT_HOPS, emulator.steps)
            node.finish()
