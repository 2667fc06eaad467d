"""The firmware-model process: answers every measurement frame with one command frame.

The firmware runs behind its drive state machine (:class:`~firmware_model.drive.Drive`):
it starts SWITCH_ON_DISABLED, answering with the disabled command (vector 000 / 50 %
duties) until a ``DriveControl`` Enable takes effect, and executes the moves it receives
(``MoveStart`` + ``MoveVelocity`` / ``MovePosition``) from their start steps. Its heartbeat
carries the drive state; its measurement watchdog puts the drive in FAULT. (A plant
heartbeat in its safe state does not: heartbeats arrive at wall-clock times, and reacting
to them would make the lockstep run differ from its offline twin.)

The firmware never paces itself: it reacts to measurements as a drive's
controller board reacts to its ADC interrupt. It stops on ``BenchControl STOP``
and, once a run has started, stops commanding (watchdog) when measurements stay
away for ``measurement_timeout`` seconds.

Time base: the measurement counter. A measurement taken after a counter gap of ``n``
(``n - 1`` measurements lost on the link) advances the firmware ``n`` control periods
(:meth:`Firmware.step` with ``periods = n``), so its references never slip behind the
plant; its record holds the last entry over the lost periods (one row per control
period), and the gaps are counted (:class:`~hil.store.records.LinkCounters`).

Invalid measurements: after ``[link] max_invalid_measurements`` consecutive measurement
frames the E2E receiver rejected (corrupt, repeated, out of sequence, synchronising), the
firmware requests the safe state once (a command with ``enable = 0``, echoing the counter
it expected next), reports ``SAFE_STATE`` in its heartbeat and stops commanding (latched
until the run ends).

Idempotent answers (a clean lockstep run): a measurement whose counter the firmware took
last and answered comes again (a second client replaying a recording of a run of the same
configuration, whose frames are the same bits, can deliver measurement ``k`` before the
plant does). Its receiver drops it as a repeat, state untouched (no estimator or controller
step). When its payload is bit-identical to the one answered, the firmware sends the same
command frame again (same bytes, same E2E counter): whichever copy reaches the plant while it
awaits that answer is taken, the others are repeats there. When the payload differs, two
senders use the measurement counters: counted (``measurement_conflicts`` in
``firmware_status.json``) and logged, never answered.
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from firmware_model.config import ControllerKind
from firmware_model.drive import Drive, StateCommand
from firmware_model.firmware import build_firmware
from firmware_model.signals import GateCommand, Measurement, PwmCommand
from hil.config import BenchMode
from hil.errors import TransportError
from hil.link.codec import BENCH_CONTROL, MEASUREMENT
from hil.link.faults import FIRMWARE_SENDS, Detector, node_injectors, unexplained
from hil.link.frames import (
    BenchCommand,
    BenchControl,
    Fault,
    FirmwareTelemetry,
    Heartbeat,
    NodeRole,
    NodeState,
)
from hil.link.motion import MoveAssembler, MovePositionFrame, MoveStartFrame, MoveVelocityFrame
from hil.link.plausible import EncoderWindow
from hil.runtime.link_twin import FirmwareEdge
from hil.runtime.node import NodeLink
from hil.runtime.rt import normal_priority
from hil.runtime.sequencer import drive_report
from hil.store.records import (
    FIRMWARE_RECORD,
    FIRMWARE_STATUS,
    FLUSH_PERIOD_S,
    FLUSH_STEPS,
    RECORD_COLUMNS,
    BackgroundWriter,
    FirmwareRecord,
    LinkCounters,
    TableWriter,
    counters_dict,
    link_counters_of,
    peak_rss_mib,
    write_status,
)
from hil.timing.hops import FIRMWARE_COLUMNS, FIRMWARE_HOPS, HOP_CYCLES, HopTrace

if TYPE_CHECKING:
    from collections.abc import Callable
    from pathlib import Path

    import can

    from hil.config import BenchConfig
    from hil.ending import EndReason
    from hil.link.codec import Codec
    from hil.link.frames import DecodedFrame

logger = logging.getLogger(__name__)

TELEMETRY_PERIOD = 1e-3
"""Simulated seconds between telemetry frame groups (~1 kHz in real time)."""


class FirmwareNode:
    """Runs the firmware model on a bus.

    Parameters
    ----------
    config : BenchConfig
        Firmware config (controller, timing).
    out : Path, optional
        Folder its record streams into (``firmware_record.f64``, ``firmware_status.json``,
        flushed every :data:`~hil.store.records.FLUSH_STEPS` steps or
        :data:`~hil.store.records.FLUSH_PERIOD_S` s); None keeps it in memory.
    bus, codec :
        The injected bus and the node's codec.
    peer_timeout : float
        Seconds to wait for the first measurement.
    measurement_timeout : float
        Seconds without a measurement, once running, before it stops commanding.
    """

    def __init__(
        self,
        config: BenchConfig,
        bus: can.BusABC,
        codec: Codec,
        *,
        peer_timeout: float = 60.0,
        measurement_timeout: float = 5.0,
        clock: Callable[[], float] = time.perf_counter,
        out: Path | None = None,
        realtime: bool | None = None,
    ) -> None:
        self.config = config
        self.out = out
        self.writer = (TableWriter(out / FIRMWARE_RECORD, len(RECORD_COLUMNS))
                       if out is not None else None)
        self.background = BackgroundWriter("firmware-writer", on_start=normal_priority)
        self.steps = 0
        if realtime is None:
            realtime = config.timing.mode is BenchMode.REALTIME
        # a clean lockstep run loses no measurement: only the next counter is taken, so a
        # replayed one a few ahead is not; real time: a jump needs the time it stands for
        # real time: the receiver's clock is the frames' bus time stamps, in wall periods
        wall_period = config.control_period * (config.timing.time_scale if realtime else 1.0)
        self.link = NodeLink(bus, codec, NodeRole.FIRMWARE, fd=config.bus.fd, clock=clock,
                             link=config.link, period_s=wall_period,
                             strict=() if realtime or config.faults.link else (MEASUREMENT,),
                             # a fault schedule bunches frames on purpose (delay, reorder):
                             # pacing is the clean stream's rule
                             paced=realtime and not config.faults.link,
                             # a run's measurements start at counter 0 (the plant's first
                             # frame; a fault schedule may take it away)
                             first=None if config.faults.link else {MEASUREMENT: 0},
                             own=FIRMWARE_SENDS)
        self.firmware = build_firmware(config.firmware)
        self.drive = Drive(self.firmware, quick_stop_alpha=config.firmware.quick_stop_alpha)
        """The drive state machine around the firmware: it executes the moves and state
        commands it receives (DriveControl, MoveStart + MoveVelocity/MovePosition)."""
        self.moves = MoveAssembler()
        self.record = FirmwareRecord()
        self.peer_timeout = peer_timeout
        self.measurement_timeout = measurement_timeout
        self.clock = clock
        self.telemetry_every = max(1, round(TELEMETRY_PERIOD / config.control_period))
        self.stopped_by = ""
        self.stop_detail = ""
        """Why a STOP may not be the bench's: it came on a stream another sender uses."""
        self.dropped_on_purpose = 0
        pwm = config.firmware.kind is ControllerKind.FOC
        self._link_faults = bool(config.faults.link)
        injectors = None
        if self._link_faults:
            self.link.period = config.control_period
            self.link.rx_step_offset = 1
            self.link.tx_step = -1
            self.link.detector = Detector(codec)
            injectors = node_injectors(config.faults, codec, "firmware", pwm=pwm,
                                       period=config.control_period, seed=config.scenario.seed)
            self.link.injectors = injectors if injectors else None
        self.max_invalid = config.link.max_invalid_measurements
        self.window: EncoderWindow | None = None
        """A measurement's encoder count must be reachable from the last one's (runs
        without a fault schedule: a scheduled encoder fault must reach the firmware)."""
        if not config.faults:
            m = config.motor  # the plant's: the physics the readings come from
            # the largest torque: the trip current or the short-circuit current (ASC)
            i_max = max(config.safety.i_trip, m.psi_p / min(m.l_d, m.l_q))
            alpha = 1.5 * m.p * m.psi_p * i_max / m.j_rotor
            self.window = EncoderWindow(config.safety.omega_trip, alpha,
                                        config.control_period,
                                        codec.sensor_layout.encoder_counts,
                                        config.link.e2e_max_delta_counter)
            self.link.receiver.plausible[codec.frame_ids[MEASUREMENT]] = self.window.check
        self.realtime = realtime
        self.guards_invalid = realtime or self._link_faults
        """Whether invalid measurements can make it request the safe state. Not in a clean
        lockstep run: its plant waits for every answer, and only the next counter is taken
        (``strict``), so no frame of another sender can lock the real stream out; frames
        another sender puts on the bus are counted, never a reason to stop. In real time
        the invalid frames must also span ``max_invalid_measurements`` periods without a
        measurement taken (a flood between two good frames does not)."""
        self.idempotent = not realtime and not self._link_faults
        """Answer a repeat of the measurement last answered again (clean lockstep)."""
        self._answer: tuple[Measurement, tuple[int, bytes]] | None = None
        """The measurement last answered and the command frame that answered it."""
        self._repeats: list[Measurement] = []
        self.answers_repeated = 0
        """Command frames sent again for a bit-identical repeat of the measurement answered."""
        self.measurement_conflicts = 0
        """Repeats of the counter answered with another payload (a second sender)."""
        if self.idempotent:
            self.link.receiver.repeated[codec.frame_ids[MEASUREMENT]] = self._on_repeat
        self.safe_state_requests = 0
        self.safe_requested_at = -1
        """Measurement counter the safe-state request echoed (-1: none)."""
        self.edge = FirmwareEdge(self.firmware, codec, self.record, self.link.injectors,
                                 drive=self.drive)
        period, edge = config.control_period, self.edge
        # the receiver's own clock (its resync silence rule): real time, the frames' bus
        # time stamps (python-can: epoch seconds); lockstep, the firmware's time base (the
        # offline twin's t_f): it does not run while no measurement is taken, so in
        # lockstep no silence lets a new sequence in
        self.link.rx_at = (None if realtime
                           else (lambda: (edge.clock.j + 1) * period))

    def faults_json(self) -> dict[str, Any]:
        """What this node's edge injected and detected (``firmware_faults.json``)."""
        link = self.link
        period = self.config.control_period
        injected = (link.injectors.as_dict(period) if link.injectors is not None
                    else {"entries": [], "injected": unexplained({}, {})})
        return {**injected,
                "detected": link.detector.as_list() if link.detector is not None else []}

    def _on_repeat(self, frame: DecodedFrame) -> None:
        payload = frame.payload
        if isinstance(payload, Measurement):
            self._repeats.append(payload)

    def _answer_repeats(self) -> None:
        """Send the answer again for each bit-identical repeat of the measurement answered
        last; count a repeat with another payload as a second sender's."""
        answer = self._answer
        for meas in self._repeats:
            if answer is not None and meas == answer[0]:
                self.link.send(answer[1])
                self.answers_repeated += 1
            elif answer is not None and meas.counter == answer[0].counter:
                self.measurement_conflicts += 1
                if self.measurement_conflicts == 1:
                    logger.warning(
                        "firmware: measurement %d came again with another payload than the "
                        "one answered: a second sender uses the measurement counters",
                        meas.counter)
        self._repeats.clear()

    def _request_safe_state(self, echo: int) -> None:
        """One command with ``enable = 0``; then the firmware stops commanding."""
        link = self.link
        command: GateCommand | PwmCommand
        if self.config.firmware.kind is ControllerKind.FOC:
            half = (1 << 11)  # 50 % duties: no voltage even if a stage ignored Enable
            command = PwmCommand(echo, half, half, half, False)
        else:
            command = GateCommand(echo, 0, False)
        link.send(link.codec.encode_command(command))
        self.safe_state_requests += 1
        self.safe_requested_at = echo
        self._answer = None  # latched: no answer is sent again
        link.state = NodeState.SAFE_STATE
        link.faults |= Fault.NO_MEASUREMENT | Fault.CORRUPT_FRAMES
        self._beat(self.clock(), force=True)
        logger.error("firmware: %d invalid measurements in a row; safe state requested "
                     "(enable = 0), stopped commanding", self.max_invalid)

    def _send_telemetry(self, vector: int | None, compute_ns: int, counter: int) -> None:
        log = self.firmware.log
        telemetry = FirmwareTelemetry(
            theta_ref=log.theta_ref, theta_hat=log.theta_hat, omega_ref=log.omega_ref,
            omega_hat=log.omega_hat, t_load_hat=log.t_load_hat, alpha_ref=log.alpha_ref,
            cost=log.cost, compute_us=compute_ns / 1e3, meas_counter=counter, vector=vector)
        for frame in self.link.codec.encode_telemetry(telemetry):
            self.link.send(frame)

    def _beat(self, now: float, *, force: bool = False) -> None:
        self.link.drive_state = self.drive.state
        self.link.beat(now, force=force)

    def _motion(self, payload: object) -> bool:
        """Handle a drive-control or move frame; True if it was one."""
        if isinstance(payload, StateCommand):
            self.drive.command(payload)
            return True
        if isinstance(payload, MoveStartFrame | MoveVelocityFrame | MovePositionFrame):
            move = self.moves.feed(payload)
            if move is not None:
                self.drive.submit(move)
            return True
        return False

    def drive_json(self) -> dict[str, Any]:
        """The drive's report (``drive.json``): transitions, moves, late moves."""
        report = drive_report(self.drive)
        report["move_frames_mismatched"] = self.moves.mismatched
        return report

    def run(self) -> None:
        """Serve measurements until STOP (or a watchdog / peer timeout)."""
        link = self.link
        link.state = NodeState.READY
        step = self.edge.step
        encode = link.codec.encode_command
        send = link.send
        started = False
        last_meas = self.clock()
        wait_start = last_meas
        n = 0
        telemetry_every = self.telemetry_every
        meas_seq = link.receiver.sequences[MEASUREMENT]
        max_invalid = self.max_invalid
        guards, realtime, window = self.guards_invalid, self.realtime, self.window
        idempotent = self.idempotent
        wall = self.config.control_period * self.config.timing.time_scale
        safe = False
        expected = 0  # the measurement counter expected next (echoed by a safe request)
        next_flush_t = self.clock() + FLUSH_PERIOD_S
        next_flush_n = FLUSH_STEPS
        clock = self.clock
        capacity = (min(self.config.steps + 16, HOP_CYCLES) if self.config.timing.statistics
                    else 0)
        hops = HopTrace(FIRMWARE_COLUMNS, capacity)
        h_counter, h_stamp, h_rx, h_stepped, h_sent = hops.columns if capacity else ([],) * 5
        while True:
            frame = link.receive(0.05)
            now = self.clock()
            self._beat(now)
            if self._repeats:
                self._answer_repeats()
            if (not safe and guards and meas_seq.consecutive_invalid >= max_invalid
                    and (not realtime
                         or meas_seq.silent_for(time.time() / wall) >= max_invalid)):
                safe = True
                self._request_safe_state(expected)
            if n >= next_flush_n or now >= next_flush_t:
                self.steps = n
                self.flush(background=True)
                next_flush_t = now + FLUSH_PERIOD_S
                next_flush_n = n + FLUSH_STEPS
            if frame is None:
                if started and now - last_meas > self.measurement_timeout:
                    link.state = NodeState.SAFE_STATE
                    link.faults |= Fault.NO_MEASUREMENT
                    self.drive.fault("no measurement (watchdog)")
                    self._beat(now, force=True)
                    raise TransportError(
                        f"watchdog: no measurement for {self.measurement_timeout:.1f} s; "
                        "stopped commanding")
                if not started and now - wait_start > self.peer_timeout:
                    raise TransportError(
                        f"no measurement within {self.peer_timeout:.0f} s on "
                        f"{link.bus.channel_info}: is `hil plant` running on this bus?")
                continue
            payload = frame.payload
            if isinstance(payload, Measurement):
                if safe:
                    last_meas = now  # latched: no more commands, but the plant is alive
                    # its time base still follows the measurements it takes: what it
                    # detects after the latch is stamped at their steps, not at the latch's
                    link.tx_step += 1 + meas_seq.last_gap
                    continue
                if not started:
                    started = True
                    link.state = NodeState.RUNNING
                    logger.info("firmware: first measurement, running")
                expected = (payload.counter + 1) & 0xFF
                if window is not None:
                    window.taken(payload)
                j, command, compute_ns = step(payload, meas_seq.last_gap)
                stepped = clock()
                link.tx_step = j
                answer = encode(command)
                send(answer)
                if idempotent:
                    self._answer = (payload, answer)
                if n < capacity:
                    h_sent[n] = clock()
                    h_stepped[n] = stepped
                    h_rx[n] = now
                    h_stamp[n] = frame.timestamp
                    h_counter[n] = payload.counter
                last_meas = now
                if n % telemetry_every == 0:
                    vector = command.vector if isinstance(command, GateCommand) else None
                    self._send_telemetry(vector, compute_ns, payload.counter)
                n += 1
                self.steps = n
            elif isinstance(payload, Heartbeat):
                if (realtime and not started and payload.role is NodeRole.PLANT
                        and payload.state is NodeState.RUNNING):
                    # the plant sends this as it starts its real-time loop: its measurement
                    # k is due no sooner than k periods after it (the pacing's start)
                    meas_seq.pace_from(frame.timestamp / wall)
            elif self._motion(payload):
                pass
            elif isinstance(payload, BenchControl) and payload.command in (
                    BenchCommand.STOP, BenchCommand.EMERGENCY_STOP):
                self.stopped_by = payload.command.name
                bc = link.receiver.sequences[BENCH_CONTROL].stats
                foreign = bc.out_of_order + bc.sync + bc.duplicate
                if foreign:
                    self.stop_detail = (
                        f"{payload.command.name} arrived on a BenchControl stream with "
                        f"{foreign} frames of another sender (replayed or forged): it may "
                        "not be the bench's")
                    logger.warning("firmware: %s", self.stop_detail)
                break
        if capacity and self.out is not None:
            hops.save(self.out / FIRMWARE_HOPS, n)
        gaps, gap_periods = self.firmware.gaps
        if gaps:
            logger.info("firmware: %d measurement gaps bridged by the counter time base "
                        "(%d control periods without a measurement)", gaps, gap_periods)
        if not safe:
            link.state = NodeState.STOPPED
        self._beat(self.clock(), force=True)

    def flush(self, ended_by: EndReason | None = None, error: str | None = None, *,
              background: bool = False) -> None:
        """Append the buffered record to ``firmware_record.f64``, rewrite the status file.

        With ``background`` (the loop's periodic flushes) the writes are handed to a
        :class:`~hil.store.records.BackgroundWriter`; without it (the last flush) the
        writes handed over before are finished first.
        """
        if self.writer is None or self.out is None:
            return
        writer, path = self.writer, self.out / FIRMWARE_STATUS
        rows = self.record.take_rows()
        status = {
            "link": counters_dict(self.counters),
            "dropped_on_purpose": self.dropped_on_purpose,
            "stopped_by": self.stopped_by or None,
            "stopped_by_detail": self.stop_detail or None,
            "second_sender": dict(self.link.receiver.stats.second_sender),
            "answers_repeated": self.answers_repeated,
            "measurement_conflicts": self.measurement_conflicts,
            "state": self.link.state.name,
            "peak_rss_mib": peak_rss_mib(),
            "ended_by": None if ended_by is None else ended_by.value,
            "error": error,
            # the drive's report and the reference it executed (tracking errors are
            # computed against it): drive.json and metrics.json of the run
            "drive": self.drive_json(),
            "profile": [list(seg) for seg in self.drive.executed_profile],
        }

        def write() -> None:
            if rows.shape[0]:
                writer.append(rows)
            write_status(path, {"steps": writer.rows, **status})

        self.background.run(write, background=background)

    def close(self) -> None:
        """Finish the writes handed to the background, close the record file."""
        try:
            self.background.close()
        finally:
            if self.writer is not None:
                self.writer.close()

    @property
    def counters(self) -> LinkCounters:
        """Frame-integrity counters of what this node received, and its time-base gaps."""
        gaps, gap_periods = self.firmware.gaps
        return replace(link_counters_of(self.link.receiver.stats), gaps=gaps,
                       gap_periods=gap_periods, safe_state_requests=self.safe_state_requests)
