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
``watchdog_ticks`` ticks (:func:`watchdog_credit`). The count cannot stall: every tick
that keeps time counts whole, and the ticks that do not count for the wall time they took.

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
from array import array
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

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
from hil.plant import layout as lay
from hil.plant.params import LatchCause, MissedCommand
from hil.runtime.link_twin import (
    CounterClock,
    MissedPolicy,
    SafeRequest,
    echo_index,
    firmware_receiver,
    placeholder_command,
    safe_request_command,
)
from hil.runtime.node import NodeLink
from hil.runtime.offline import build_plant
from hil.runtime.rt import GcPause, RtReport, apply_rt, node_settings
from hil.runtime.sequencer import enable_steps, schedule
from hil.store.records import (
    FLUSH_PERIOD_S,
    FLUSH_STEPS,
    PLANT_ROWS,
    PLANT_SAMPLES,
    PLANT_STATUS,
    TIMING_COLUMNS,
    BackgroundWriter,
    PlantTiming,
    TableWriter,
    counters_dict,
    link_counters_of,
    peak_rss_mib,
    write_status,
)
from hil.timing.hops import HOP_CYCLES, PLANT_COLUMNS, PLANT_HOPS, HopTrace
from hil.timing.pacer import Pacer

if TYPE_CHECKING:
    from collections.abc import Callable
    from pathlib import Path

    import can
    from numpy.typing import NDArray

    from firmware_model.signals import Command
    from hil.config import BenchConfig
    from hil.ending import EndReason
    from hil.link.frames import DecodedFrame
    from hil.plant.faults import PlantFaultSchedule

logger = logging.getLogger(__name__)

ANSWERED_KEPT = 1_000_000
"""Ticks whose applied command's index a real-time fault run keeps (8 MB at most)."""
TRUTH_PERIOD = 1e-3
"""Simulated seconds between ground-truth frames (~1 kHz in real time)."""


WATCHDOG_RING_TICKS = 65536
"""Real time: a silence of this many ticks trips the watchdog whatever their timing (the
plant keeps the watchdog's count for that many ticks back; 65 536 ticks are 11 minutes at a
10 ms period, far beyond any stall a run survives)."""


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


class PlantStream:
    """The plant's records streamed into its ``--out`` folder (see :mod:`hil.store.records`).

    :meth:`flush` drains the emulator's rows and samples and the timing samples into
    append-only tables and rewrites ``plant_status.json``; memory stays flat and a
    plant killed outright leaves every step up to its last flush.
    """

    def __init__(self, out: Path) -> None:
        self.rows = TableWriter(out / PLANT_ROWS, lay.ROW_WIDTH)
        self.samples = TableWriter(out / PLANT_SAMPLES, lay.SAMPLE_WIDTH)
        self.timing = {name: TableWriter(out / f"plant_{name}.f64", 1)
                       for name in TIMING_COLUMNS}
        self.status_path = out / PLANT_STATUS
        self.background = BackgroundWriter("plant-writer")

    def close(self) -> None:
        """Finish the writes handed to the background, close every table."""
        try:
            self.background.close()
        finally:
            for writer in (self.rows, self.samples, *self.timing.values()):
                writer.close()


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
                             # for yet (run_realtime's plausible), a bound on the plant's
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
        self._stats = config.timing.statistics
        self.answered: list[int] = []
        """Real time with link faults: per tick, the measurement index the applied command
        answered (-1: none yet), for the faults report and its tests."""
        self._shown_latch = LatchCause.NONE
        self._link_faults = bool(config.faults.link)
        self._fault_loop = self._link_faults
        if self._link_faults:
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

    def _arm_due(self, k: int) -> None:
        """Arm the disable latch's release for the bench's Enables due at step ``k``."""
        arms = self._arms
        while arms and arms[0] <= k:
            arms.pop(0)
            self.emulator.arm_release()

    def _send_due(self, k: int) -> None:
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

    def _send_measurement(self, meas: Measurement, k: int) -> bool:
        """Send measurement k (through the link faults, if any); True when it went out."""
        link = self.link
        link.tx_step = k
        frame = link.codec.encode_measurement(meas)
        link.send(frame)
        if link.injectors is None:
            return True
        return frame in link.last_sent

    def _send_truth(self, meas: Measurement, command: Command) -> None:
        p = self.emulator.plant
        vector = command.vector if isinstance(command, GateCommand) else None
        truth = PlantTruth(theta=p._theta, omega=p._omega, t_load=p.state.t_load,
                           i_d=p._i_d, i_q=p._i_q, meas_counter=meas.counter, vector=vector)
        for frame in self.link.codec.encode_truth(truth):
            self.link.send(frame)

    def _check_peer(self, frame: DecodedFrame) -> None:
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

    def _show_latch(self) -> None:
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
        idle = emulator._idle_command()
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
                self._trip(self.emulator.steps)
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
                    if self._stats:
                        self.timing.latency_us.append((self.clock() - sent_at) * 1e6)
                    return payload
                self.timing.stale_commands += 1
            else:
                self._check_peer(frame)

    def _answers_expected(self, frame: DecodedFrame) -> bool:
        payload = frame.payload
        return (not isinstance(payload, GateCommand | PwmCommand)
                or payload.counter == self._expected_echo)

    def run_lockstep(self, steps: int, progress: Callable[[int, int], None] | None = None) -> None:
        """Run ``steps`` control periods, one per command frame."""
        if self._fault_loop:
            self._run_lockstep_faults(steps, progress)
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
        command: Command = emulator._idle_command()  # before the first command: 000 / 50 %
        t_first = clock()
        try:
            for k in range(steps):
                now = clock()
                timing.tick.append(now)
                timing.late_us.append(0.0)
                safe_tick = False
                self._send_due(k)
                link.tx_step = k
                self._send_measurement(meas, k)
                command = self._await_command(meas.counter, now)
                if k % truth_every == 0:
                    self._send_truth(meas, command)
                self._arm_due(k)
                meas = emulator.step(command, safe_tick=safe_tick)
                if emulator.latched:
                    self._show_latch()
                if k >= self._next_flush_k or now >= self._next_flush_t:
                    self.flush(background=True)
                if progress is not None and k % 1000 == 0:
                    progress(k, steps)
        finally:
            timing.loop_wall_s = clock() - t_first
            self._finish()

    def _run_lockstep_faults(self, steps: int,
                             progress: Callable[[int, int], None] | None) -> None:
        """Lockstep with link faults: the twin of :func:`hil.runtime.link_twin.run_twin`.

        The plant waits for exactly the command frames the firmware will send this step:
        it knows which of its own frames the firmware accepts (a copy of the firmware's
        receiver fed with what the plant sent) and what the firmware's sender-side faults
        make of each answer (a copy of the firmware's injectors: the schedule is
        deterministic), including the firmware's safe-state request after ``[link]
        max_invalid_measurements`` invalid measurements in a row and its silence after it.
        It then applies the newest command it accepted, else what ``[safety]
        missed_command`` says, as real time does.
        """
        link = self.link
        emulator = self.emulator
        timing = self.timing
        cfg = self.config
        pwm = emulator.pwm
        node_id = link.codec.node_id
        shadow_codec = Codec(node_id=node_id)
        fw_view = firmware_receiver(cfg, shadow_codec)
        fw_request = SafeRequest(cfg.link.max_invalid_measurements)
        fw_tx = node_injectors(cfg.faults, shadow_codec, "firmware", pwm=pwm,
                               period=cfg.control_period, seed=cfg.scenario.seed)
        fw_clock = CounterClock()
        fw_meas = fw_view.sequences[MEASUREMENT]
        cmd_name = PWM_COMMAND if pwm else GATE_COMMAND
        cmd_ids = {link.codec.frame_ids[GATE_COMMAND], link.codec.frame_ids[PWM_COMMAND]}
        meas = emulator.start()
        link.state = NodeState.RUNNING
        link.beat(force=True)
        policy = MissedPolicy(emulator._idle_command(), cfg.safety.missed_command,
                              cfg.timing.watchdog_ticks,
                              round(cfg.safety.safe_hold_s / cfg.control_period), steps,
                              cfg.safety.hold_max_ticks)
        clock = self.clock
        try:
            for k in range(steps):
                if k >= policy.stop_at:
                    break
                now = clock()
                timing.tick.append(now)
                timing.late_us.append(0.0)
                self._send_due(k)
                link.tx_step = k
                frame = link.codec.encode_measurement(meas)
                link.send(frame)
                sent = link.last_sent if link.injectors is not None else [frame]
                expect = 0
                for fid, data in sent:
                    d = fw_view.handle(fid, data, 0.0, (fw_clock.j + 1) * cfg.control_period)
                    if fw_request.due(fw_view):  # the firmware's enable = 0, then silence
                        ph = shadow_codec.encode_command(
                            safe_request_command(pwm, fw_request.expected))
                        expect += len(fw_tx.emit(cmd_name, fw_clock.j, ph))
                        continue
                    if (d is None or not isinstance(d.payload, Measurement)
                            or fw_request.requested):
                        continue
                    j = fw_clock.index(d.payload.counter, fw_meas.last_gap)
                    fw_request.stepped(d.payload.counter)
                    ph = shadow_codec.encode_command(placeholder_command(pwm, d.payload.counter))
                    expect += len(fw_tx.emit(cmd_name, j, ph))
                self._await_frames(expect, cmd_ids, k, policy, now)
                applied, safe_tick = policy.command(k)
                if policy.tripped_now:
                    self._trip(k)
                if k % self.truth_every == 0:
                    self._send_truth(meas, applied)
                self._arm_due(k)
                meas = emulator.step(applied, safe_tick=safe_tick)
                if emulator.latch_cause != self._shown_latch:
                    self._show_latch()
                if progress is not None and k % 1000 == 0:
                    progress(k, steps)
        finally:
            self._finish()

    def _await_frames(self, expect: int, cmd_ids: set[int], k: int, policy: MissedPolicy,
                      sent_at: float) -> None:
        """Receive ``expect`` command-ID frames and offer the accepted ones to ``policy``."""
        link = self.link
        got = 0
        deadline = sent_at + self.command_timeout
        while got < expect:
            now = self.clock()
            remaining = deadline - now
            if remaining <= 0.0:
                self._trip(self.emulator.steps)
                raise TransportError(
                    f"watchdog: {expect - got} of {expect} expected command frames for "
                    f"measurement {k} missing after {self.command_timeout:.1f} s (firmware "
                    "stopped or bus down); plant in safe state")
            link.beat(now)
            msg, frame = link.receive_message(remaining)
            if msg is None:
                continue
            if msg.arbitration_id in cmd_ids:
                got += 1
                if frame is None:
                    continue
                payload = frame.payload
                if isinstance(payload, GateCommand | PwmCommand):
                    idx = echo_index(k, payload.counter)
                    if policy.offer(idx, payload):
                        if idx == k and self._stats:
                            self.timing.latency_us.append((self.clock() - sent_at) * 1e6)
                    else:
                        self.timing.stale_commands += 1
            elif frame is not None:
                self._check_peer(frame)

    # --------------------------------------------------------------- real time
    def run_realtime(self, steps: int) -> None:
        """Run ``steps`` ticks on the wall clock (see the module docstring)."""
        link = self.link
        emulator = self.emulator
        timing = self.timing
        stats = self._stats
        cfg = self.config.timing
        pacer = Pacer(self.config.control_period * cfg.time_scale, spin=cfg.spin_us * 1e-6,
                      clock=self.clock, adaptive=cfg.adaptive_spin,
                      min_spin=min(20e-6, cfg.spin_us * 1e-6))
        self.rt_report = apply_rt(node_settings(cfg, "plant"))
        clock = self.clock
        receive = link.receive
        watchdog_ticks = cfg.watchdog_ticks
        period = pacer.period
        credit = 0.0  # the ticks the firmware had to answer in, summed from tick 0
        # kept for the last WATCHDOG_RING_TICKS ticks (a silence that long trips anyway)
        credit_ring = max(WATCHDOG_RING_TICKS, watchdog_ticks + 2)
        # ``credit`` at the last ticks (index k % credit_ring), raw doubles: no per-tick objects
        credit_at = array("d", bytes(8 * credit_ring))
        t_prev = 0.0
        truth_every = self.truth_every
        sent_at: dict[int, float] = {}
        state = {"newest": -1}
        idle: Command = emulator._idle_command()  # before the first command: 000 / 50 %
        applied = idle
        missed_policy = self.config.safety.missed_command
        hold_max = self.config.safety.hold_max_ticks
        missed_run = 0  # ticks in a row without a fresh command
        hold_ticks = round(self.config.safety.safe_hold_s / self.config.control_period)
        stop_at = steps
        answered_at_trip: int | None = None
        commands: dict[int, Command] = {}
        last_sent = -1
        prev_sent = True
        hops = HopTrace(PLANT_COLUMNS, min(steps, HOP_CYCLES) if stats else 0)
        h_tick, h_sent, h_stamp, h_arrived = hops.columns
        hop_cycles = hops.capacity

        def plausible(frame: DecodedFrame) -> bool:
            # a command answers a measurement sent and not answered yet; any other came
            # from another sender and never touches the command stream's E2E reference
            payload = frame.payload
            if not isinstance(payload, GateCommand | PwmCommand):
                return True
            j = last_sent - ((last_sent - payload.counter) & 0xFF)
            return j >= 0 and j > state["newest"]

        for name in (GATE_COMMAND, PWM_COMMAND):
            link.receiver.plausible[link.codec.frame_ids[name]] = plausible

        def poll(timeout: float) -> None:
            frame = receive(timeout)
            if frame is None:
                return
            payload = frame.payload
            if isinstance(payload, GateCommand | PwmCommand):
                arrived = clock()
                # unwrap the 8-bit echo to the newest measurement index it can answer
                j = last_sent - ((last_sent - payload.counter) & 0xFF)
                if j < 0 or j <= state["newest"]:
                    timing.stale_commands += 1
                    return
                state["newest"] = j
                commands[j] = payload
                sent = sent_at.pop(j, None)
                if stats and sent is not None:
                    timing.latency_us.append((arrived - sent) * 1e6)
                    if j < hop_cycles:
                        h_arrived[j] = arrived
                        h_stamp[j] = frame.timestamp
            else:
                self._check_peer(frame)

        applied_index = -1
        answered = self.answered if self._link_faults else None
        meas = emulator.start()
        gc_pause = GcPause()
        gc_pause.start()
        pacer.start()
        # the RUNNING heartbeat right at the schedule's start (after the collection above):
        # the firmware paces the measurement stream from it (SequenceChecker.pace_from)
        link.state = NodeState.RUNNING
        link.beat(force=True)
        cpu0 = time.process_time()
        t_first = clock()
        try:
            for k in range(steps):
                if k >= stop_at:
                    break
                late = pacer.wait(k, poll)
                t_tick = clock()
                if stats:
                    timing.tick.append(t_tick)
                    timing.late_us.append(late * 1e6)
                self._send_due(k)
                sent = self._send_measurement(meas, k)
                if sent:
                    sent_at[k] = t_sent = clock()
                    if k < hop_cycles:
                        h_tick[k] = t_tick
                        h_sent[k] = t_sent
                last_sent = k
                newest = state["newest"]
                if k > 0:
                    credit += watchdog_credit(t_tick - t_prev, period)
                credit_at[k % credit_ring] = credit
                t_prev = t_tick
                if k > 0 and newest < k - 1 and stop_at == steps:
                    # a measurement dropped on purpose has no command that could be late
                    if prev_sent or newest < k - 2:
                        timing.deadline_misses += 1
                        timing.deadline_miss_ticks.append(k)
                        link.faults |= Fault.DEADLINE_MISS
                    silent = k - 1 - newest
                    # the time the firmware had since measurement newest + 1 went out
                    if silent >= watchdog_ticks and (
                            silent >= credit_ring - 1 or
                            credit - credit_at[(newest + 1) % credit_ring]
                            >= watchdog_ticks - 0.5):
                        self._trip(k)
                        stop_at = k + hold_ticks  # the safe state's decay, then the end
                        answered_at_trip = newest
                prev_sent = sent
                safe_tick = False
                if newest >= 0 and newest in commands:
                    applied = commands.pop(newest)
                    commands.clear()
                    applied_index = newest
                    missed_run = 0
                elif k > 0:  # no fresh command for this tick
                    timing.missed_ticks.append(k)
                    missed_run += 1
                    if missed_policy is MissedCommand.ZERO or (
                            missed_policy is MissedCommand.HOLD and missed_run > hold_max):
                        applied = idle
                    elif missed_policy is MissedCommand.SAFE:
                        safe_tick = True
                if answered is not None and len(answered) < ANSWERED_KEPT:
                    answered.append(applied_index)
                if k % truth_every == 0:
                    self._send_truth(meas, applied)
                self._arm_due(k)
                meas = emulator.step(applied, safe_tick=safe_tick)
                if emulator.latch_cause != self._shown_latch:
                    self._show_latch()
                link.beat(t_tick)
                if stats:
                    timing.busy_us.append((clock() - t_tick) * 1e6)
                if k >= self._next_flush_k or t_tick >= self._next_flush_t:
                    timing.last_answered = state["newest"]
                    self.flush(background=True)
                if len(sent_at) > 512:
                    for old in [i for i in sent_at if i < k - 256]:
                        del sent_at[old]
        except TransportError:
            # cut off from the bus (the hub or the adapter gone): no command can come any
            # more, so the safe state latches now (the watchdog would after watchdog_ticks)
            # and its decay is stepped to the end of safe_hold_s; the run then ends as the
            # transport error it is (docs/design/safe_state.md)
            left = min(stop_at - emulator.steps, hold_ticks) if emulator.latched else hold_ticks
            if not emulator.latched:
                emulator.latch(LatchCause.WATCHDOG)
                logger.error("bus lost at tick %d: safe state (%s) at once, stepped for "
                             "%d ticks", emulator.steps, self.config.safety.safe_state.value,
                             left)
            for _ in range(max(left, 0)):
                emulator.step(idle)
            raise
        finally:
            timing.loop_wall_s = clock() - t_first
            gc_pause.stop()
            timing.loop_cpu_s = time.process_time() - cpu0
            # the newest command answered when the watchdog tripped (or at the end)
            timing.last_answered = (state["newest"] if answered_at_trip is None
                                    else answered_at_trip)
            if stats and self.stream is not None:
                hops.save(self.stream.status_path.parent / PLANT_HOPS, self.emulator.steps)
            self._finish()

    # ------------------------------------------------------------------- end
    def _trip(self, k: int) -> None:
        """Watchdog: the safe state latched (the plant's physics applies it), reported."""
        self.timing.watchdog_tick = k
        self.emulator.latch(LatchCause.WATCHDOG)
        logger.error("watchdog: no command for %d ticks at tick %d; safe state (%s)",
                     self.config.timing.watchdog_ticks, k,
                     self.config.safety.safe_state.value)
        self._show_latch()

    def flush(self, ended_by: EndReason | None = None, error: str | None = None, *,
              background: bool = False) -> None:
        """Stream what is buffered to the ``--out`` tables and rewrite the status file.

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
        stream = self.stream
        if stream is None:
            return
        timing = self.timing
        tables: list[tuple[TableWriter, NDArray[np.float64]]] = []
        if self.emulator._started:
            rows, samples = self.emulator.drain()
            tables += [(stream.samples, samples), (stream.rows, rows)]
        for name, writer in stream.timing.items():
            values = getattr(timing, name)
            if values:
                tables.append((writer, np.asarray(values, dtype=np.float64).reshape(-1, 1)))
                values.clear()
        timing.cycles = self.emulator.steps
        timing.link = link_counters_of(self.link.receiver.stats)
        status = {
            "leg_transitions": self.emulator.leg_transitions if self.emulator._started else 0,
            "plant_intervals": self.emulator.intervals,
            "deadline_misses": timing.deadline_misses,
            "stale_commands": timing.stale_commands,
            "watchdog_tick": timing.watchdog_tick,
            "last_answered": timing.last_answered,
            "dropped_on_purpose": timing.dropped_on_purpose,
            "missed_ticks": list(timing.missed_ticks),
            "deadline_miss_ticks": list(timing.deadline_miss_ticks),
            "loop_cpu_s": timing.loop_cpu_s,
            "loop_wall_s": timing.loop_wall_s,
            "cycles": timing.cycles,
            "link": counters_dict(timing.link),
            "second_sender": dict(self.link.receiver.stats.second_sender),
            "state": self.link.state.name,
            "peak_rss_mib": peak_rss_mib(),
            "ended_by": None if ended_by is None else ended_by.value,
            "error": error,
        }

        def write() -> None:
            for writer, data in tables:
                writer.append(data)
            write_status(stream.status_path, {"steps": stream.rows.rows,
                                              "samples": stream.samples.rows, **status})

        stream.background.run(write, background=background)

    def _finish(self) -> None:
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
