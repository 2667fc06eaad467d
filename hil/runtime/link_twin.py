"""The offline twin of a run with link faults: both nodes' edges without a bus.

A lockstep bench with link faults puts frames on the bus that the sender's injector
changed (:mod:`hil.link.faults`), and each receiver keeps or rejects them. Offline, the
same happens here frame by frame: the plant's measurement frames (the DBC's quantised
values, encoded by the same codec) go through the plant's injectors into the firmware's
receiver; each accepted measurement is one firmware step, whose command frame goes
through the firmware's injectors into the plant's receiver; the plant applies the newest
command it accepted, else what ``[safety] missed_command`` says (as real time does). When
``watchdog_ticks`` steps pass without a fresh command the plant's watchdog latches the
safe state (its physics, :mod:`hil.plant`) and the run ends ``safe_hold_s`` later. The
firmware's own reaction is mirrored too: after ``[link] max_invalid_measurements``
consecutive measurement frames its E2E receiver rejected it sends one command with
``enable = 0`` (echoing the counter it expected next; the plant latches the safe state on
it) and stops commanding (:class:`SafeRequest`). So a lockstep fault run equals this twin
bit for bit.

Only used when the schedule has link faults: without them the compiled loop of
:mod:`hil.runtime.offline` runs (identical results, ~50x faster).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from firmware_model.config import ControllerKind
from firmware_model.drive import Drive
from firmware_model.firmware import build_firmware
from firmware_model.signals import GateCommand, Measurement, PwmCommand
from hil.ending import EndReason, interrupt_reason
from hil.link.codec import GATE_COMMAND, MEASUREMENT, PWM_COMMAND, Codec
from hil.link.faults import Detector, NodeInjectors, node_injectors
from hil.link.receiver import FrameReceiver
from hil.plant.params import LatchCause, MissedCommand
from hil.runtime.progress import PROGRESS_EVERY, ProgressCallback
from hil.runtime.sequencer import deliver, drive_report, enable_steps, schedule
from hil.store.records import FirmwareRecord

if TYPE_CHECKING:
    from firmware_model.firmware import Firmware
    from firmware_model.signals import Command
    from hil.config import BenchConfig



class CounterClock:
    """The firmware's step index: one period per taken measurement plus the gap its E2E
    receiver bridged before it (``last_gap``, never more than ``e2e_max_delta_counter - 1``:
    a replayed or forged counter can never move it further).

    Examples
    --------
    >>> c = CounterClock()
    >>> [c.index(v, gap) for v, gap in ((0, 0), (1, 0), (3, 1), (7, 3))]
    [0, 1, 3, 7]
    """

    def __init__(self) -> None:
        self.j = -1

    def index(self, counter: int, gap: int) -> int:
        """Index of the measurement carrying ``counter`` taken after ``gap`` lost ones."""
        self.j = counter if self.j < 0 else self.j + gap + 1
        return self.j


def echo_index(newest_sent: int, echo: int) -> int:
    """The measurement index an echoed 8-bit counter answers (the newest one it can)."""
    return newest_sent - ((newest_sent - echo) & 0xFF)


@dataclass(slots=True)
class FirmwareEdge:
    """The firmware's reaction to one accepted measurement, shared by node and twin."""

    firmware: Firmware
    codec: Codec
    record: FirmwareRecord
    injectors: NodeInjectors | None
    clock: CounterClock = field(default_factory=CounterClock)
    drive: Drive | None = None
    """The drive state machine around ``firmware`` (its steps go through it), if any."""

    def step(self, meas: Measurement, gap: int = 0) -> tuple[int, Command, int]:
        """Step the firmware on ``meas``, taken by its receiver after ``gap`` lost
        measurements (its ``last_gap``): (its index j, the command, compute ns)."""
        prev = self.clock.j
        j = self.clock.index(meas.counter, gap)
        periods = 1 if prev < 0 else j - prev  # the counter time base (a gap of n = n)
        self.record.pad_to(j)
        stepper = self.firmware.step if self.drive is None else self.drive.step
        t0 = time.perf_counter_ns()
        command = stepper(meas, periods)
        t1 = time.perf_counter_ns()
        self.record.append(self.firmware.log, t1 - t0)
        return j, command, t1 - t0


@dataclass(slots=True)
class TwinResult:
    """What the twin's edges saw (for the faults report)."""

    plant_injectors: NodeInjectors
    firmware_injectors: NodeInjectors
    plant_rx: FrameReceiver
    firmware_rx: FrameReceiver
    plant_detector: Detector
    firmware_detector: Detector
    watchdog_step: int = -1
    """Step at which the plant's watchdog latched the safe state (-1: never)."""
    physical: dict[int, dict[str, Any]] = field(default_factory=dict)
    """Sensor / power-stage faults: when each acted."""
    ended_by: EndReason = EndReason.COMPLETED
    """How the twin's loop ended (completion or the signal that stopped it)."""

    def faults_json(self, period: float) -> dict[str, Any]:
        """The per-node sections of the faults report (the nodes write the same)."""
        return {
            "plant": {**self.plant_injectors.as_dict(period),
                      "detected": self.plant_detector.as_list()},
            "firmware": {**self.firmware_injectors.as_dict(period),
                         "detected": self.firmware_detector.as_list()},
        }


class MissedPolicy:
    """What the plant applies each step of a fault run: the newest command it accepted, else
    ``[safety] missed_command`` (hold, zero or the safe state for that step); after
    ``watchdog_ticks`` steps without a fresh command the watchdog latches the safe state and
    the run ends ``safe_hold`` steps later (so the trace shows the decay). Shared by the
    lockstep plant and the offline twin, so both apply the same command every step; the
    real-time plant (:mod:`hil.runtime.plant_realtime`) applies the same rule
    (:meth:`apply`) with its own, wall-clock watchdog.
    """

    def __init__(self, idle: Command, missed: MissedCommand, watchdog_ticks: int,  # noqa: PLR0917
                 safe_hold: int, steps: int, hold_max: int = 1) -> None:
        self.idle = idle
        self.hold_max = hold_max
        """``"hold"``: ticks in a row the last command is held, then zero voltage."""
        self.missed_run = 0
        self.applied: Command = idle
        self.missed = missed
        self.watchdog_ticks = watchdog_ticks
        self.safe_hold = safe_hold
        self.stop_at = steps
        self.newest = -1
        self._fresh: Command | None = None
        self.watchdog_step = -1
        self.tripped_now = False
        self.applied_index = -1
        """The measurement index the applied command answered (-1: none yet)."""

    def offer(self, index: int, command: Command) -> bool:
        """An accepted command answering measurement ``index``; True when it is the newest."""
        if index > self.newest:
            self.newest = index
            self._fresh = command
            return True
        return False

    def apply(self, k: int) -> tuple[Command, bool]:
        """The missed-command rule alone: the command for step ``k`` (the newest offered
        since the last step, else what ``missed`` says) and whether the step is a
        safe-state tick. :attr:`missed_run` > 0 after it: step ``k`` had no fresh command.
        """
        fresh, self._fresh = self._fresh, None
        safe_tick = False
        if fresh is not None:
            self.applied = fresh
            self.applied_index = self.newest
            self.missed_run = 0
        elif k > 0:
            self.missed_run += 1
            if self.missed is MissedCommand.ZERO or (
                    self.missed is MissedCommand.HOLD and self.missed_run > self.hold_max):
                self.applied = self.idle
            elif self.missed is MissedCommand.SAFE:
                safe_tick = True
        return self.applied, safe_tick

    def command(self, k: int) -> tuple[Command, bool]:
        """The command for step ``k`` and whether the step is a safe-state tick
        (:meth:`apply`), and the watchdog: ``watchdog_ticks`` steps after the newest
        answered measurement it trips (:attr:`tripped_now`)."""
        self.tripped_now = False
        applied, safe_tick = self.apply(k)
        if (self.watchdog_step < 0 and k - self.newest >= self.watchdog_ticks):
            self.watchdog_step = k
            self.tripped_now = True
            self.stop_at = k + self.safe_hold
        return applied, safe_tick


class SafeRequest:
    """The firmware's safe-state request (``hil.runtime.firmware_node``), as a shadow.

    After ``max_invalid`` consecutive measurement frames the firmware's receiver rejected,
    the firmware sends one command with ``enable = 0`` echoing :attr:`expected` (the counter
    after the last measurement it stepped on) and answers no measurement after it.

    Examples
    --------
    >>> from hil.link.codec import Codec
    >>> rx = FrameReceiver(Codec())
    >>> r = SafeRequest(3)
    >>> r.stepped(7); r.expected
    8
    >>> r.due(rx)  # nothing invalid yet
    False
    """

    __slots__ = ("expected", "max_invalid", "requested")

    def __init__(self, max_invalid: int) -> None:
        self.max_invalid = max_invalid
        self.requested = False
        self.expected = 0

    def stepped(self, counter: int) -> None:
        """The firmware stepped on the measurement carrying ``counter``."""
        self.expected = (counter + 1) & 0xFF

    def due(self, rx: FrameReceiver) -> bool:
        """True once: when ``rx`` (the firmware's receiver) has just reached the limit."""
        if (not self.requested
                and rx.sequences[MEASUREMENT].consecutive_invalid >= self.max_invalid):
            self.requested = True
            return True
        return False


def safe_request_command(pwm: bool, echo: int) -> Command:
    """The firmware's safe-state request: ``enable = 0``, echoing ``echo`` (FOC: 50 % duties,
    no voltage even if a stage ignored Enable)."""
    if pwm:
        half = 1 << 11
        return PwmCommand(echo, half, half, half, False)
    return GateCommand(echo, 0, False)


def firmware_receiver(config: BenchConfig, codec: Codec) -> FrameReceiver:
    """A receiver set as a node's (``[link]`` E2E keys, the resync silence in control
    periods of the node's own clock)."""
    return FrameReceiver(codec, max_delta=config.link.e2e_max_delta_counter,
                         min_ok=config.link.e2e_min_ok_to_valid,
                         period_s=config.control_period,
                         silence=config.link.resync_silence_periods)


def placeholder_command(pwm: bool, counter: int) -> Command:
    """A command echoing ``counter`` (its frame stands in for the firmware's in a shadow)."""
    if pwm:
        return PwmCommand(counter, 0, 0, 0)
    return GateCommand(counter, 0)


def run_twin(config: BenchConfig, plant: Any, steps: int,
             progress: ProgressCallback | None = None, *,
             codec: Codec | None = None) -> tuple[FirmwareRecord, TwinResult, bool]:
    """Run ``steps`` steps of ``plant`` (a started :class:`PlantEmulator`) with link faults.

    Returns the firmware record (one row per step), the edges' view and whether Ctrl-C
    stopped it.
    """
    # real-time-only kinds (babble: a third node) have no sender here: the twin of a real-time
    # run with them leaves them out (`hil simulate` refuses them up front)
    node_id = config.bus.node_id
    pwm = config.firmware.kind is ControllerKind.FOC
    period = config.control_period
    seed = config.scenario.seed
    # the two senders' codecs: one catalogue (``codec``'s, if given), their own counters
    base = codec if codec is not None else Codec(node_id=node_id)
    codec_p, codec_f = base.sibling(), base.sibling()
    p_inj = node_injectors(config.faults, codec_p, "plant", pwm=pwm, period=period, seed=seed)
    f_inj = node_injectors(config.faults, codec_f, "firmware", pwm=pwm, period=period,
                           seed=seed)
    rx_f, rx_p = firmware_receiver(config, codec_f), firmware_receiver(config, codec_p)
    request = SafeRequest(config.link.max_invalid_measurements)
    meas_seq = rx_f.sequences[MEASUREMENT]
    det_f, det_p = Detector(codec_f), Detector(codec_p, period=period)
    record = FirmwareRecord()
    firmware = build_firmware(config.firmware)
    drive = Drive(firmware, quick_stop_alpha=config.firmware.quick_stop_alpha)
    items = schedule(config, codec_p)  # the plant process's sequencer
    arms = enable_steps(items)
    nxt = na = 0
    latched = 0  # periods the firmware's time base moved since its safe-state request
    edge = FirmwareEdge(firmware, codec_f, record, f_inj, drive=drive)
    cmd_name = PWM_COMMAND if pwm else GATE_COMMAND
    meas = plant.measurement
    policy = MissedPolicy(plant.idle_command(), config.safety.missed_command,
                          config.timing.watchdog_ticks,
                          round(config.safety.safe_hold_s / period), steps,
                          config.safety.hold_max_ticks)
    interrupted = False
    reason = EndReason.COMPLETED
    try:
        for k in range(steps):
            if k >= policy.stop_at:
                break
            t = k * period
            while nxt < len(items) and items[nxt].send_step <= k:
                deliver(drive, items[nxt].item)  # sent right before measurement k
                nxt += 1
            while na < len(arms) and arms[na] <= k:  # the bench enables the drive
                plant.arm_release()
                na += 1
            for fid, data in p_inj.emit(MEASUREMENT, k, codec_p.encode_measurement(meas)):
                # the firmware's own time (see NodeLink); after its safe-state request it
                # follows the measurements it takes, as the node's does
                t_f = (edge.clock.j + latched + 1) * period
                d = rx_f.handle(fid, data, t, t_f)
                det_f.observe(fid, d.counter if d is not None else None, d is None, t_f)
                answers: list[tuple[int, bytes]] = []
                if request.due(rx_f):
                    answers = f_inj.emit(cmd_name, edge.clock.j, codec_f.encode_command(
                        safe_request_command(pwm, request.expected)))
                elif (d is not None and isinstance(d.payload, Measurement)
                      and not request.requested):
                    j, command, _ = edge.step(d.payload, meas_seq.last_gap)
                    request.stepped(d.payload.counter)
                    answers = f_inj.emit(cmd_name, j, codec_f.encode_command(command))
                if request.requested and d is not None and isinstance(d.payload, Measurement):
                    latched += 1 + meas_seq.last_gap
                for gid, gdata in answers:
                    e = rx_p.handle(gid, gdata, t)
                    echo = (e.payload.counter
                            if e is not None and isinstance(e.payload, GateCommand | PwmCommand)
                            else None)
                    det_p.observe(gid, e.counter if e is not None else None, e is None,
                                  det_p.command_time(k, echo))
                    if e is None or not isinstance(e.payload, GateCommand | PwmCommand):
                        continue
                    policy.offer(echo_index(k, e.payload.counter), e.payload)
            applied, safe_tick = policy.command(k)
            if policy.tripped_now:
                plant.latch(LatchCause.WATCHDOG)
            meas = plant.step(applied, safe_tick=safe_tick)
            if progress is not None and k % PROGRESS_EVERY == 0:
                progress(k, steps)
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM, SIGHUP: keep the steps completed
        interrupted = True
        reason = interrupt_reason(exc)
    watchdog_step = policy.watchdog_step
    record.pad_to(plant.steps)
    del record.theta_ref[plant.steps:]
    for name in ("omega_ref", "theta_hat", "omega_hat", "t_load_hat", "cost", "step_ns"):
        del getattr(record, name)[plant.steps:]
    record.profile = drive.executed_profile
    record.drive = drive_report(drive)
    return record, TwinResult(p_inj, f_inj, rx_p, rx_f, det_p, det_f,
                              watchdog_step, ended_by=reason), interrupted
