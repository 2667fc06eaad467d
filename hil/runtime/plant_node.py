"""The plant emulator process: measurements out, gate commands in.

*Lockstep*: the plant sends measurement k, waits for the command that echoes
counter k, advances one control period with it and sends measurement k + 1.

*Real time*: tick k is due at ``t0 + k * control_period * time_scale`` on the
wall clock. At tick k the plant sends measurement k and applies, over period k,
the newest command it holds: normally the one answering measurement k - 1
(actuation delay of one step, as a real drive; the firmware compensates). A
command that has not arrived by its tick is a deadline miss: a late one takes
over at the next tick; a tick with no fresh command at all applies what
``[safety] missed_command`` says (``"zero"``, the default: zero voltage for that
tick; ``"hold"``: the previous command again; ``"safe"``: the safe state's
physics for that tick, not latched). No command at all for ``watchdog_ticks``
ticks trips the watchdog: the plant latches its safe state
(``[safety] safe_state``: active short circuit or freewheel through the diodes),
keeps stepping it for ``safe_hold_s`` of simulated time so the trace shows the
currents decaying, and ends the run. A plant cut off from the bus (the hub or its
adapter gone) latches its safe state at once, steps it for ``safe_hold_s`` without pacing
and ends with the transport error. The watchdog counts the ticks the firmware had to
answer in since the first measurement it left unanswered went out: a tick is a whole one
when at least half a period of wall time passed since the previous one, and the fraction
of a period that passed otherwise. When the plant itself
was held up (the machine took its CPU) it catches up with ticks back to back, and those
give the firmware no time, so a stall of the whole machine longer than the watchdog does
not trip it; a firmware that stops answering a plant on time trips it after exactly
``watchdog_ticks`` ticks (:func:`~hil.runtime.plant_realtime.watchdog_credit`). The count
cannot stall: every tick that keeps time counts whole, and the ticks that do not count for
the wall time they took.

Protection (both modes): the plant's over-current and over-speed trips, checked
inside the integration, and a command with ``enable`` False latch the safe state;
the firmware's commands then no longer reach the legs. The latch shows in the
heartbeat (state SAFE_STATE, fault bits) and in the trace (``latch`` column) and
holds until a ``BenchControl RESET`` frame.

Either way the run starts when the firmware's heartbeat is heard and ends with
a ``BenchControl STOP`` frame. The bench's sequencer runs here (the bench's side of the
link): right before measurement k the plant sends the scenario's moves and drive commands
due at k (:mod:`hil.runtime.sequencer`), so no extra node joins the bus.
"""

from __future__ import annotations

import bisect
import logging
import time
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from firmware_model.drive import IMMEDIATE, DriveCommand, StateCommand
from firmware_model.signals import GateCommand, Measurement, PwmCommand
from hil.errors import TransportError
from hil.link.codec import (
    FIRMWARE_HEARTBEAT,
    GATE_COMMAND,
    MEASUREMENT,
    PLANT_HEARTBEAT,
    PWM_COMMAND,
    TRUTH_CURRENT,
    TRUTH_POSITION,
    Codec,
)
from hil.link.faults import Detector, node_injectors, unexplained
from hil.link.frames import (
    BenchCommand,
    BenchControl,
    Fault,
    Heartbeat,
    NodeRole,
    NodeState,
    PlantTruth,
    RunMode,
)
from hil.plant.params import LatchCause
from hil.runtime.node import NodeLink
from hil.runtime.offline import build_plant
from hil.runtime.plant_lockstep import LockstepFaultLoop
from hil.runtime.plant_realtime import RealtimeLoop
from hil.runtime.plant_stream import PlantStream
from hil.runtime.sequencer import enable_steps, schedule
from hil.store.records import (
    FLUSH_PERIOD_S,
    FLUSH_STEPS,
    PlantTiming,
    link_counters_of,
)

if TYPE_CHECKING:
    from collections.abc import Callable
    from pathlib import Path

    import can

    from firmware_model.signals import Command
    from hil.config import BenchConfig
    from hil.ending import EndReason
    from hil.link.frames import DecodedFrame
    from hil.plant.faults import PlantFaultSchedule
    from hil.runtime.rt import RtReport

logger = logging.getLogger(__name__)

TRUTH_PERIOD = 1e-3
"""Simulated seconds between ground-truth frames (~1 kHz in real time)."""


class PlantNode:
    """Runs a :class:`~hil.plant.emulator.PlantEmulator` against firmware on a bus.

    Parameters
    ----------
    config : BenchConfig
        Plant, scenario, timing and fault injection.
    out : Path, optional
        Folder the records stream into (:class:`PlantStream`); None keeps them in memory.
    bus : can.BusABC
        An open bus (injected; not closed here).
    codec : Codec
        The DBC codec for the configured node id.
    realtime : bool
        Pace on the wall clock instead of one period per command.
    peer_timeout : float
        Seconds to wait for the firmware's first heartbeat.
    command_timeout : float
        Lockstep watchdog: seconds without the awaited command.
    faults : PlantFaultSchedule, optional
        Physical faults (:mod:`hil.plant.faults`), applied exactly as offline.
    """

    def __init__(
        self,
        config: BenchConfig,
        bus: can.BusABC,
        codec: Codec,
        *,
        realtime: bool = False,
        peer_timeout: float = 30.0,
        command_timeout: float = 5.0,
        clock: Callable[[], float] = time.perf_counter,
        out: Path | None = None,
        faults: PlantFaultSchedule | None = None,
        sequencer: bool = True,
    ) -> None:
        self.config = config
        self.stream = PlantStream(out) if out is not None else None
        self._next_flush_t = 0.0
        self._next_flush_k = 0
        self.realtime = realtime
        self.link = NodeLink(bus, codec, NodeRole.PLANT, fd=config.bus.fd, clock=clock,
                             link=config.link,
                             period_s=config.control_period * (
                                 config.timing.time_scale if realtime else 1.0),
                             # not paced: in real time a command is taken only when it
                             # answers a measurement this plant sent and has no answer
                             # for yet (RealtimeLoop.plausible), a bound on the plant's
                             # own clock that a second sender cannot move; pacing the
                             # command stream too would count the firmware's catch-up
                             # after a stall (its answers in a burst) as foreign
                             own=(MEASUREMENT, PLANT_HEARTBEAT, TRUTH_POSITION, TRUTH_CURRENT))
        period, link = config.control_period, self.link
        # the receiver's own clock (its resync silence rule): the frames' bus time stamps in
        # real time, the plant's step in lockstep (the offline twin's time of its receiver)
        link.rx_at = None if realtime else (lambda: link.tx_step * period)
        if realtime:
            # the loop below implements the one-step actuation delay itself
            config = replace(config, timing=replace(config.timing, actuation_delay_steps=0))
        self.emulator = build_plant(config, faults)
        self.peer_timeout = peer_timeout
        self.command_timeout = command_timeout
        self._expected_echo = -1
        """The measurement counter a lockstep command must echo (clean lockstep)."""
        self.clock = clock
        self.timing = PlantTiming()
        self.rt_report: RtReport | None = None
        """What the real-time hygiene did (set by :meth:`run_realtime`)."""
        self.truth_every = max(1, round(TRUTH_PERIOD / config.control_period))
        self.stats = config.timing.statistics
        """Keep the per-cycle timing statistics (``[timing] statistics``)."""
        self.answered: list[int] = []
        """Real time with link faults: per tick, the measurement index the applied command
        answered (-1: none yet), for the faults report and its tests."""
        self._shown_latch = LatchCause.NONE
        self.link_faults = bool(config.faults.link)
        """The fault schedule has link faults (a real-time run keeps :attr:`answered`)."""
        self._fault_loop = self.link_faults
        if self.link_faults:
            self.link.period = config.control_period
            self.link.detector = Detector(codec, period=config.control_period)
            injectors = node_injectors(
                config.faults, codec, "plant", pwm=self.emulator.pwm,
                period=config.control_period, seed=config.scenario.seed)
            self.link.injectors = injectors if injectors else None
        self.schedule = schedule(config, codec) if sequencer else []
        """The scenario's moves and drive commands (the bench's sequencer)."""
        self._next_item = 0
        self.items_sent = 0
        self._arms = enable_steps(self.schedule)
        """Steps at which the bench enables the drive (its own sequencer's, and Enables it
        sees from another bench sender such as ``hil move``): the plant's disable latch is
        released by the next enabled command after each (:meth:`PlantEmulator.arm_release`)."""

    def faults_json(self) -> dict[str, Any]:
        """What this node's edge injected and detected (``plant_faults.json``)."""
        link = self.link
        period = self.config.control_period
        injected = (link.injectors.as_dict(period) if link.injectors is not None
                    else {"entries": [], "injected": unexplained({}, {})})
        return {**injected,
                "detected": link.detector.as_list() if link.detector is not None else [],
                "applied_answer": self.answered}

    def arm_due(self, k: int) -> None:
        """Arm the disable latch's release for the bench's Enables due at step ``k``."""
        arms = self._arms
        while arms and arms[0] <= k:
            arms.pop(0)
            self.emulator.arm_release()

    def send_due(self, k: int) -> None:
        """Send the sequencer's items due at step ``k`` (before measurement k)."""
        items = self.schedule
        i = self._next_item
        codec = self.link.codec
        while i < len(items) and items[i].send_step <= k:
            item = items[i].item
            if isinstance(item, StateCommand):
                self.link.send(codec.motion.encode_state_command(item))
            else:
                for frame in codec.motion.encode_move(item):
                    self.link.send(frame)
            self.items_sent += 1
            i += 1
        self._next_item = i

    # ------------------------------------------------------------------ common
    def wait_for_firmware(self) -> None:
        """Beat until the firmware's heartbeat is heard (READY or RUNNING)."""
        link = self.link
        link.state = NodeState.READY
        deadline = self.clock() + self.peer_timeout
        while True:
            now = self.clock()
            if now > deadline:
                raise TransportError(
                    f"no firmware heartbeat within {self.peer_timeout:.0f} s "
                    f"on {link.bus.channel_info}: is `hil firmware` running on this bus?")
            link.beat(now)
            frame = link.receive(0.05)
            if frame is not None and link.peer_heartbeat_ok(frame, NodeRole.FIRMWARE):
                hb = frame.payload
                assert isinstance(hb, Heartbeat)
                if hb.state in (NodeState.READY, NodeState.RUNNING):
                    return

    def send_measurement(self, meas: Measurement, k: int) -> bool:
        """Send measurement k (through the link faults, if any); True when it went out."""
        link = self.link
        link.tx_step = k
        frame = link.codec.encode_measurement(meas)
        link.send(frame)
        if link.injectors is None:
            return True
        return frame in link.last_sent

    def send_truth(self, meas: Measurement, command: Command) -> None:
        """The plant's true state (``PlantTruth`` frames), stamped with measurement
        ``meas`` and the applied ``command``."""
        state = self.emulator.plant.state
        vector = command.vector if isinstance(command, GateCommand) else None
        truth = PlantTruth(theta=state.theta, omega=state.omega, t_load=state.t_load,
                           i_d=state.i_d, i_q=state.i_q, meas_counter=meas.counter,
                           vector=vector)
        for frame in self.link.codec.encode_truth(truth):
            self.link.send(frame)

    def check_peer(self, frame: DecodedFrame) -> None:
        payload = frame.payload
        if (isinstance(payload, Heartbeat) and payload.role is NodeRole.FIRMWARE
                and payload.state is NodeState.FAULT):
            hb = self.link.receiver.sequences[FIRMWARE_HEARTBEAT].stats
            foreign = hb.out_of_order + hb.sync + hb.duplicate
            raise TransportError(
                "firmware reports FAULT" + (
                    f" (on a FirmwareHeartbeat stream with {foreign} frames of another "
                    "sender: the FAULT may be forged)" if foreign else ""))
        if isinstance(payload, BenchControl) and payload.command is BenchCommand.RESET:
            self.reset_latch()
        if isinstance(payload, StateCommand) and payload.command is DriveCommand.ENABLE:
            # another bench sender (`hil move`) enables the drive
            at = self.emulator.steps if payload.start_step == IMMEDIATE else payload.start_step
            bisect.insort(self._arms, at)

    def reset_latch(self) -> None:
        """``BenchControl RESET``: clear the latched safe state and its fault bits."""
        if self.emulator.latched:
            logger.info("RESET: latch %s cleared", self.emulator.latch_cause)
        self.emulator.reset_latch()
        self._shown_latch = LatchCause.NONE
        self.link.faults &= ~(Fault.OVER_CURRENT | Fault.NO_COMMAND)
        if self.link.state is NodeState.SAFE_STATE:
            self.link.state = NodeState.RUNNING

    def show_latch(self) -> None:
        """Reflect a new latch in the heartbeat (state, fault bits) and the log."""
        cause = self.emulator.latch_cause
        if cause == self._shown_latch:
            return
        self._shown_latch = cause
        link = self.link
        if cause == LatchCause.NONE:  # a disable latch released: the drive was enabled again
            if link.state is NodeState.SAFE_STATE:
                link.state = NodeState.RUNNING
            return
        link.state = NodeState.SAFE_STATE
        if cause & LatchCause.OVER_CURRENT:
            link.faults |= Fault.OVER_CURRENT
        if cause & LatchCause.WATCHDOG:
            link.faults |= Fault.NO_COMMAND
        if cause == LatchCause.DISABLE:
            logger.info("enable = 0 (a disabled drive or its safe-state request) at t = %.6f "
                        "s; plant in safe state (%s)", self.emulator.latch_time or 0.0,
                        self.config.safety.safe_state.value)
        elif cause & ~LatchCause.WATCHDOG:
            logger.error("protection latched (%s) at t = %.6f s; plant in safe state (%s)",
                         cause, self.emulator.latch_time or 0.0,
                         self.config.safety.safe_state.value)
        try:
            link.beat(force=True)
        except Exception:
            logger.warning("could not send the safe-state heartbeat", exc_info=True)

    def _hold_safe_state(self) -> None:
        """After a watchdog latch: keep stepping the safe state for ``safe_hold_s``."""
        emulator = self.emulator
        idle = emulator.idle_command()
        for _ in range(round(self.config.safety.safe_hold_s / self.config.control_period)):
            emulator.step(idle)

    # ---------------------------------------------------------------- lockstep
    def _await_command(self, counter: int, sent_at: float) -> Command:
        link = self.link
        self._expected_echo = counter
        deadline = sent_at + self.command_timeout
        while True:
            now = self.clock()
            remaining = deadline - now
            if remaining <= 0.0:
                self.trip(self.emulator.steps)
                self._hold_safe_state()
                raise TransportError(
                    f"watchdog: no command for measurement {counter} within "
                    f"{self.command_timeout:.1f} s (firmware stopped or bus down); "
                    "plant in safe state")
            link.beat(now)
            frame = link.receive(remaining)
            if frame is None:
                continue
            payload = frame.payload
            if isinstance(payload, GateCommand | PwmCommand):
                if payload.counter == counter:
                    if self.stats:
                        self.timing.latency_us.append((self.clock() - sent_at) * 1e6)
                    return payload
                self.timing.stale_commands += 1
            else:
                self.check_peer(frame)

    def _answers_expected(self, frame: DecodedFrame) -> bool:
        payload = frame.payload
        return (not isinstance(payload, GateCommand | PwmCommand)
                or payload.counter == self._expected_echo)

    def run_lockstep(self, steps: int, progress: Callable[[int, int], None] | None = None) -> None:
        """Run ``steps`` control periods, one per command frame."""
        if self._fault_loop:
            LockstepFaultLoop(self, steps).run(progress)
            return
        link = self.link
        emulator = self.emulator
        timing = self.timing
        # the firmware answers each measurement once, in order: a command echoing another
        # measurement than the one just sent came from another sender (a replay, a forger):
        # it is counted and never touches the command stream's E2E reference
        for name in (GATE_COMMAND, PWM_COMMAND):
            link.receiver.plausible[link.codec.frame_ids[name]] = self._answers_expected
        meas = emulator.start()
        link.state = NodeState.RUNNING
        link.beat(force=True)
        truth_every = self.truth_every
        clock = self.clock
        command: Command = emulator.idle_command()  # before the first command: 000 / 50 %
        t_first = clock()
        try:
            for k in range(steps):
                now = clock()
                timing.tick.append(now)
                timing.late_us.append(0.0)
                safe_tick = False
                self.send_due(k)
                link.tx_step = k
                self.send_measurement(meas, k)
                command = self._await_command(meas.counter, now)
                if k % truth_every == 0:
                    self.send_truth(meas, command)
                self.arm_due(k)
                meas = emulator.step(command, safe_tick=safe_tick)
                if emulator.latched:
                    self.show_latch()
                if self.flush_due(k, now):
                    self.flush(background=True)
                if progress is not None and k % 1000 == 0:
                    progress(k, steps)
        finally:
            timing.loop_wall_s = clock() - t_first
            self.finish()

    # --------------------------------------------------------------- real time
    def run_realtime(self, steps: int) -> None:
        """Run ``steps`` ticks on the wall clock (see the module docstring and
        :class:`~hil.runtime.plant_realtime.RealtimeLoop`)."""
        RealtimeLoop(self, steps).run()

    # ------------------------------------------------------------------- end
    def trip(self, k: int) -> None:
        """Watchdog: the safe state latched (the plant's physics applies it), reported."""
        self.timing.watchdog_tick = k
        self.emulator.latch(LatchCause.WATCHDOG)
        logger.error("watchdog: no command for %d ticks at tick %d; safe state (%s)",
                     self.config.timing.watchdog_ticks, k,
                     self.config.safety.safe_state.value)
        self.show_latch()

    def flush_due(self, k: int, now: float) -> bool:
        """True when step ``k`` at wall time ``now`` is due a periodic :meth:`flush`."""
        return k >= self._next_flush_k or now >= self._next_flush_t

    def flush(self, ended_by: EndReason | None = None, error: str | None = None, *,
              background: bool = False) -> None:
        """Stream what is buffered to the ``--out`` tables and rewrite the status file
        (:meth:`PlantStream.flush <hil.runtime.plant_stream.PlantStream.flush>`; nothing
        without ``--out``).

        With ``background`` (the control loop's periodic flushes) the buffers are taken
        here and written by the stream's :class:`~hil.store.records.BackgroundWriter`, so
        a write the kernel holds up never holds up a tick; without it (the last flush) every
        write handed over before is finished first and this one is done at once.

        Raises :class:`~hil.errors.DiskFullError` when the disk (or file-size limit) is
        full (from the background: at the next flush); the rows written before stay
        readable.
        """
        self._next_flush_k = self.emulator.steps + FLUSH_STEPS
        self._next_flush_t = self.clock() + FLUSH_PERIOD_S
        if self.stream is not None:
            self.stream.flush(self.emulator, self.timing, self.link, ended_by, error,
                              background=background)

    def finish(self) -> None:
        self.timing.cycles = self.emulator.steps
        if self.link.state is not NodeState.SAFE_STATE:
            self.link.state = NodeState.STOPPED
        self.timing.link = link_counters_of(self.link.receiver.stats)
        self.stop_peers()

    def stop_peers(self) -> None:
        """Tell the firmware the run is over (BenchControl STOP) and beat the final state."""
        link = self.link
        mode = RunMode.REALTIME if self.realtime else RunMode.LOCKSTEP
        try:
            link.send(link.codec.encode_control(
                BenchControl(command=BenchCommand.STOP, mode=mode,
                             seed=self.config.scenario.seed & 0xFFFF_FFFF)))
            link.beat(force=True)
        except Exception as exc:  # the bus may be gone already; the run's log still counts
            logger.warning("could not send STOP to the firmware: %s", exc)

    @property
    def steps_done(self) -> int:
        """Control periods completed."""
        return self.emulator.steps
