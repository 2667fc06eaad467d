"""The transport's own floor: echo round trip of a measurement frame on a bus.

An echo node answers every ``Measurement`` with a ``GateCommand`` echoing its
counter (the same frames and codec work as the firmware, no control law), so
bench latencies can be read against what the link alone costs.
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
import time
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from firmware_model.signals import GateCommand, Measurement
from hil.errors import TransportError
from hil.link.bus import transport
from hil.link.codec import Codec
from hil.link.frames import BenchCommand, BenchControl, Heartbeat, NodeRole, NodeState
from hil.runtime.connect import open_armed_bus, settings_argument
from hil.runtime.node import NodeLink
from hil.timing.stats import histogram_us, summary_us

if TYPE_CHECKING:
    import can

    from hil.config import BusSettings


def run_echo(bus: can.BusABC, codec: Codec, *, idle_timeout: float = 30.0) -> int:
    """Answer measurements until STOP or ``idle_timeout`` s of silence; returns answers."""
    link = NodeLink(bus, codec, NodeRole.FIRMWARE)
    link.state = NodeState.READY
    answered = 0
    last = time.perf_counter()
    while time.perf_counter() - last < idle_timeout:
        link.beat()
        frame = link.receive(0.05)
        if frame is None:
            continue
        last = time.perf_counter()
        payload = frame.payload
        if isinstance(payload, Measurement):
            link.send(codec.encode_command(GateCommand(counter=payload.counter, vector=0)))
            answered += 1
        elif isinstance(payload, BenchControl) and payload.command is BenchCommand.STOP:
            break
    return answered


def ping(bus: can.BusABC, codec: Codec, *, count: int, interval: float,
         reply_timeout: float = 1.0, peer_timeout: float = 60.0) -> dict[str, Any]:
    """Send ``count`` measurements ``interval`` s apart; statistics of the echo round trip."""
    link = NodeLink(bus, codec, NodeRole.PLANT)
    deadline = time.perf_counter() + peer_timeout
    while True:  # wait for the echo node's heartbeat
        if time.perf_counter() > deadline:
            raise TransportError(f"no echo node heard within {peer_timeout:.0f} s")
        link.beat()
        frame = link.receive(0.05)
        if frame is not None and isinstance(frame.payload, Heartbeat):
            break
    rtt_us: list[float] = []
    lost = 0
    next_send = time.perf_counter()
    for k in range(count):
        while time.perf_counter() < next_send:
            pass
        next_send += interval
        sent = time.perf_counter()
        link.send(codec.encode_measurement(Measurement(counter=k & 0xFF, i_a_code=0,
                                                       i_b_code=0, encoder_count=0)))
        wait_until = sent + reply_timeout
        while True:
            left = wait_until - time.perf_counter()
            if left <= 0.0:
                lost += 1
                break
            frame = link.receive(left)
            if (frame is not None and isinstance(frame.payload, GateCommand)
                    and frame.payload.counter == k & 0xFF):
                rtt_us.append((time.perf_counter() - sent) * 1e6)
                break
    link.send(codec.encode_control(BenchControl(command=BenchCommand.STOP)))
    return {"count": count, "interval_us": interval * 1e6, "lost": lost,
            "rtt_us": summary_us(rtt_us), "histogram_us": histogram_us(rtt_us),
            "samples_us": rtt_us}


def probe(settings: BusSettings, *, count: int = 2000, interval: float = 1e-3,
          armed: bool = False) -> dict[str, Any]:
    """Start an echo node in a child process on the configured bus and ping it.

    Both send measurement and gate frames: the bus must be virtual by its own account
    (:func:`hil.link.bus.require_armed`) or ``armed``; checked before the echo starts.
    """
    codec = Codec(node_id=settings.node_id)
    with transport(settings.interface, settings.channel) as resolved:
        bus_settings = replace(settings, interface=resolved.interface,
                               channel=str(resolved.channel))
        bus = open_armed_bus(bus_settings, armed=armed,
                             what="probe's measurement and gate frames")
        cmd = [sys.executable, "-m", "hil.cli.main", "probe", "--echo",
               *settings_argument(bus_settings), *(["--arm"] if armed else [])]
        echo = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
        try:
            result = ping(bus, codec, count=count, interval=interval)
        finally:
            bus.shutdown()
            try:
                echo.wait(10.0)
            except subprocess.TimeoutExpired:
                echo.kill()
                with contextlib.suppress(subprocess.TimeoutExpired):
                    echo.wait(5.0)
    result["interface"] = resolved.interface
    result["channel"] = str(resolved.channel)
    return result
