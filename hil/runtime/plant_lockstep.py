"""The plant's lockstep loop with link faults (:class:`LockstepFaultLoop`): the twin of
:func:`hil.runtime.link_twin.run_twin` on the bus."""

from __future__ import annotations

from typing import TYPE_CHECKING

from firmware_model.signals import GateCommand, Measurement, PwmCommand
from hil.errors import TransportError
from hil.link.codec import GATE_COMMAND, MEASUREMENT, PWM_COMMAND
from hil.link.faults import node_injectors
from hil.link.frames import NodeState
from hil.runtime.link_twin import (
    CounterClock,
    MissedPolicy,
    SafeRequest,
    echo_index,
    firmware_receiver,
    placeholder_command,
    safe_request_command,
)

if TYPE_CHECKING:
    from collections.abc import Callable

    from hil.runtime.plant_node import PlantNode


class LockstepFaultLoop:
    """Lockstep with link faults over ``steps`` steps of ``node``.

    The plant waits for exactly the command frames the firmware will send this step:
    it knows which of its own frames the firmware accepts (a copy of the firmware's
    receiver fed with what the plant sent) and what the firmware's sender-side faults
    make of each answer (a copy of the firmware's injectors: the schedule is
    deterministic), including the firmware's safe-state request after ``[link]
    max_invalid_measurements`` invalid measurements in a row and its silence after it.
    It then applies the newest command it accepted, else what ``[safety]
    missed_command`` says (:class:`MissedPolicy`), as real time does.
    """

    def __init__(self, node: PlantNode, steps: int) -> None:
        self.node = node
        self.steps = steps

    def run(self, progress: Callable[[int, int], None] | None) -> None:
        """Run the steps (``progress(k, steps)`` every 1000)."""
        node = self.node
        steps = self.steps
        link = node.link
        emulator = node.emulator
        timing = node.timing
        cfg = node.config
        pwm = emulator.pwm
        shadow_codec = link.codec.sibling()  # the firmware's sender: its own counters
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
        policy = MissedPolicy(emulator.idle_command(), cfg.safety.missed_command,
                              cfg.timing.watchdog_ticks,
                              round(cfg.safety.safe_hold_s / cfg.control_period), steps,
                              cfg.safety.hold_max_ticks)
        clock = node.clock
        try:
            for k in range(steps):
                if k >= policy.stop_at:
                    break
                now = clock()
                timing.tick.append(now)
                timing.late_us.append(0.0)
                node.send_due(k)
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
                    node.trip(k)
                if k % node.truth_every == 0:
                    node.send_truth(meas, applied)
                node.arm_due(k)
                meas = emulator.step(applied, safe_tick=safe_tick)
                node.show_latch()
                if progress is not None and k % 1000 == 0:
                    progress(k, steps)
        finally:
            node.finish()

    def _await_frames(self, expect: int, cmd_ids: set[int], k: int,
                      policy: MissedPolicy, sent_at: float) -> None:
        """Receive ``expect`` command-ID frames and offer the accepted ones to ``policy``."""
        node = self.node
        link = node.link
        got = 0
        deadline = sent_at + node.command_timeout
        while got < expect:
            now = node.clock()
            remaining = deadline - now
            if remaining <= 0.0:
                node.trip(node.emulator.steps)
                raise TransportError(
                    f"watchdog: {expect - got} of {expect} expected command frames for "
                    f"measurement {k} missing after {node.command_timeout:.1f} s (firmware "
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
                        if idx == k and node.stats:
                            node.timing.latency_us.append((node.clock() - sent_at) * 1e6)
                    else:
                        node.timing.stale_commands += 1
            elif frame is not None:
                node.check_peer(frame)
