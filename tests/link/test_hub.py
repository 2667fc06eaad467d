"""Real processes over the embedded hub (python-can-remote on 127.0.0.1): no mocks."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from firmware_model.signals import GateCommand, Measurement
from hil.errors import TransportError
from hil.link.bus import is_virtual, make_message, open_bus, socketcan_available, transport
from hil.link.codec import Codec
from hil.link.hub import EmbeddedHub
from hil.link.receiver import FrameReceiver

if TYPE_CHECKING:
    from collections.abc import Callable

    import can

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
PEER = HERE / "_echo_peer.py"

pytestmark = pytest.mark.timeout(120)


def _start_peer(channel: str, count: int, interface: str = "remote") -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, str(PEER), channel, str(count), interface],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline().strip()
    assert line == "READY", (line, proc.stderr.read() if proc.stderr else "")
    return proc


def _collect(bus: can.BusABC, rx: FrameReceiver, n: int, timeout: float) -> list[GateCommand]:
    got: list[GateCommand] = []
    deadline = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        msg = bus.recv(0.5)
        if msg is None:
            continue
        frame = rx.handle_message(msg)
        if frame is not None and isinstance(frame.payload, GateCommand):
            got.append(frame.payload)
    return got


def test_two_process_round_trip_in_order(fresh_hub: str) -> None:
    _round_trip("remote", fresh_hub, n_lockstep=50, n_burst=200)


@pytest.mark.vcan
@pytest.mark.skipif(not socketcan_available("vcan0"), reason="no SocketCAN vcan0 here (CI VM)")
def test_two_process_round_trip_on_vcan0() -> None:
    _round_trip("socketcan", "vcan0", n_lockstep=20, n_burst=100)


def _round_trip(interface: str, channel: str, *, n_lockstep: int, n_burst: int) -> None:
    peer = _start_peer(channel, n_lockstep + n_burst, interface)
    codec = Codec()
    rx = FrameReceiver(codec)
    bus = open_bus(interface, channel)
    try:
        # lockstep: one measurement, wait for its command
        for k in range(n_lockstep):
            bus.send(make_message(*codec.encode_measurement(Measurement(k % 256, k, -k, k))))
            (cmd,) = _collect(bus, rx, 1, 10.0)
            assert cmd == GateCommand(k % 256, (k % 256) % 8)
        # burst: the hub keeps order and loses nothing
        for k in range(n_lockstep, n_lockstep + n_burst):
            bus.send(make_message(*codec.encode_measurement(Measurement(k % 256, 0, 0, 0))))
        burst = _collect(bus, rx, n_burst, 30.0)
        assert [c.counter for c in burst] == [
            k % 256 for k in range(n_lockstep, n_lockstep + n_burst)
        ]
        stats = rx.stats
        assert (stats.lost, stats.duplicate, stats.out_of_order, stats.corrupt) == (0, 0, 0, 0)
        assert stats.streams["GateCommand"].accepted == n_lockstep + n_burst
    finally:
        bus.shutdown()
    out, err = peer.communicate(timeout=30)
    assert peer.returncode == 0, err
    received, accepted, corrupt, lost, duplicate = map(int, out.split("STATS")[1].split())
    assert accepted == received == n_lockstep + n_burst
    assert (corrupt, lost, duplicate) == (0, 0, 0)


def test_receiver_ignores_garbage_from_a_peer(hub: str) -> None:
    codec = Codec()
    rx = FrameReceiver(codec)
    a = open_bus("remote", hub)
    b = open_bus("remote", hub)
    try:
        good = codec.encode_measurement(Measurement(1, 2, 3, 4))
        a.send(make_message(0x021, bytes(8)))  # bad CRC
        a.send(make_message(0x021, good[1][:5]))  # bad DLC
        a.send(make_message(0x123, b"\x01"))  # unknown
        a.send(make_message(*good))
        frames = []
        deadline = time.monotonic() + 10
        while rx.stats.received < 4 and time.monotonic() < deadline:
            msg = b.recv(0.5)
            if msg is not None:
                frames.append(rx.handle_message(msg))
        assert [f is not None for f in frames] == [False, False, False, True]
        assert (rx.stats.crc_errors, rx.stats.dlc_errors, rx.stats.unknown_id) == (1, 1, 1)
    finally:
        a.shutdown()
        b.shutdown()


def test_hub_channel_is_local_and_virtual(hub: str) -> None:
    assert hub.startswith("ws://127.0.0.1:")
    assert is_virtual("remote", hub)


def test_given_busy_port_is_a_transport_error(hub: str) -> None:
    port = int(hub.rsplit(":", 1)[1].strip("/"))
    with pytest.raises(TransportError, match="cannot start the embedded CAN hub"):
        EmbeddedHub(port, startup_timeout=10).start()


def test_hub_stops_on_exception_and_port_is_released(free_port: Callable[[], int]) -> None:
    port = free_port()
    hub = EmbeddedHub(port)

    def fail_inside() -> None:
        with hub:
            assert hub.running
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        fail_inside()
    assert not hub.running
    with EmbeddedHub(port) as again:  # same port free again
        assert again.port == port
    hub.stop()  # idempotent


def test_remote_without_hub_is_a_clear_transport_error(free_port: Callable[[], int]) -> None:
    channel = f"ws://127.0.0.1:{free_port()}/"
    with pytest.raises(TransportError, match="no hub listening"):
        open_bus("remote", channel)


def test_transport_auto_starts_and_stops_a_hub() -> None:
    with transport("auto") as t:
        assert t.interface in ("remote", "socketcan")
        assert t.channel is not None
        bus = open_bus(t.interface, t.channel)
        bus.shutdown()
    if t.interface == "remote":
        with pytest.raises(TransportError):
            open_bus("remote", t.channel)


def test_hil_hub_cli_prints_channel_and_stops_on_sigterm() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil.cli.main", "hub"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
    )
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        assert "channel=ws://127.0.0.1:" in first
        channel = first.split("channel=")[1].strip()
        bus = open_bus("remote", channel)
        bus.shutdown()
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=20)
        assert proc.returncode == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    with pytest.raises(TransportError):
        open_bus("remote", channel)


def test_the_hub_server_asked_to_stop_twice_stops_once_without_a_traceback() -> None:
    """Its stdin closed (the parent gone) and SIGTERM twice, all at once: one clean exit
    (before the fix, the second signal interrupted the shutdown with a traceback, 3 runs
    in 5)."""
    for _ in range(5):
        proc = subprocess.Popen([sys.executable, "-m", "hil.link.hub_server", "--watch-stdin"],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        assert proc.stdout is not None
        assert proc.stdin is not None
        assert proc.stdout.readline().startswith("HUB-READY ")
        proc.stdin.close()
        proc.send_signal(signal.SIGTERM)
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(timeout=30)
        assert proc.stderr is not None
        err = proc.stderr.read()
        proc.stdout.close()
        proc.stderr.close()
        assert code == 0, err
        assert "Traceback" not in err, err
