"""The plant emulator process: measurements out, gate commands in (lockstep pacing).

Lockstep: the plant sends measurement k, waits for the command that echoes
counter k, advances one control period with it and sends measurement k + 1.
It starts when it hears the firmware's heartbeat and ends with a
``BenchControl STOP`` frame.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from firmware_model.signals import GateCommand, PwmCommand
from hil.errors import TransportError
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
from hil.runtime.node import NodeLink
from hil.runtime.offline import build_plant

if TYPE_CHECKING:
    import can

    from firmware_model.signals import Command, Measurement
    from hil.config import BenchConfig
    from hil.link.codec import Codec

logger = logging.getLogger(__name__)

TRUTH_PERIOD = 1e-3
"""Simulated seconds between ground-truth frames (~1 kHz in real time)."""


class PlantNode:
    """Runs a :class:`~hil.plant.emulator.PlantEmulator` against firmware on a bus.

    Parameters
    ----------
    config : BenchConfig
        Plant, scenario and timing.
    bus : can.BusABC
        An open bus (injected; not closed here).
    codec : Codec
        The DBC codec for the configured node id.
    peer_timeout : float
        Seconds to wait for the firmware's first heartbeat.
    command_timeout : float
        Seconds without the awaited command after which the watchdog trips.
    """

    def __init__(
        self,
        config: BenchConfig,
        bus: can.BusABC,
        codec: Codec,
        *,
        peer_timeout: float = 30.0,
        command_timeout: float = 5.0,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.config = config
        self.link = NodeLink(bus, codec, NodeRole.PLANT, fd=config.bus.fd, clock=clock)
        self.emulator = build_plant(config)
        self.peer_timeout = peer_timeout
        self.command_timeout = command_timeout
        self.clock = clock
        self.stale_commands = 0
        self.truth_every = max(1, round(TRUTH_PERIOD / config.control_period))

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

    def _await_command(self, counter: int) -> Command:
        link = self.link
        deadline = self.clock() + self.command_timeout
        while True:
            now = self.clock()
            remaining = deadline - now
            if remaining <= 0.0:
                link.state = NodeState.SAFE_STATE
                link.faults |= Fault.NO_COMMAND
                link.beat(force=True)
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
                    return payload
                self.stale_commands += 1
            elif isinstance(payload, Heartbeat) and payload.role is NodeRole.FIRMWARE and (
                    payload.state is NodeState.FAULT):
                raise TransportError("firmware reports FAULT")

    def _send_truth(self, meas: Measurement, command: Command) -> None:
        p = self.emulator.plant
        vector = command.vector if isinstance(command, GateCommand) else None
        truth = PlantTruth(theta=p._theta, omega=p._omega, t_load=p.load.at(p._t),
                           i_d=p._i_d, i_q=p._i_q, meas_counter=meas.counter, vector=vector)
        for frame in self.link.codec.encode_truth(truth):
            self.link.send(frame)

    def run_lockstep(self, steps: int, progress: Callable[[int, int], None] | None = None) -> None:
        """Run ``steps`` control periods, one per command frame."""
        link = self.link
        emulator = self.emulator
        meas = emulator.start()
        link.state = NodeState.RUNNING
        link.beat(force=True)
        encode = link.codec.encode_measurement
        send = link.send
        truth_every = self.truth_every
        try:
            for k in range(steps):
                send(encode(meas))
                command = self._await_command(meas.counter)
                if k % truth_every == 0:
                    self._send_truth(meas, command)
                meas = emulator.step(command)
                if progress is not None and k % 1000 == 0:
                    progress(k, steps)
        finally:
            link.state = NodeState.STOPPED
            self.stop_peers()

    def stop_peers(self) -> None:
        """Tell the firmware the run is over (BenchControl STOP) and beat STOPPED."""
        link = self.link
        try:
            link.send(link.codec.encode_control(
                BenchControl(command=BenchCommand.STOP, mode=RunMode.LOCKSTEP,
                             seed=self.config.scenario.seed & 0xFFFF_FFFF)))
            link.beat(force=True)
        except Exception:  # the bus may be gone already; the run's log still counts
            logger.warning("could not send STOP to the firmware", exc_info=True)

    @property
    def steps_done(self) -> int:
        """Control periods completed."""
        return self.emulator.steps

    def summary(self) -> dict[str, float | int]:
        """Counters worth reporting."""
        s = self.link.receiver.stats
        return {"steps": self.steps_done, "stale_commands": self.stale_commands,
                "frames_lost": s.lost, "frames_corrupt": s.corrupt,
                "frames_duplicate": s.duplicate, "frames_out_of_order": s.out_of_order,
                "sent": self.link.sent}
