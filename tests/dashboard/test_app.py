"""LiveDashboard on real buses (virtual in-process; the embedded hub for the CLI)."""

from __future__ import annotations

import re
import subprocess
import sys
import time
from io import StringIO
from typing import TYPE_CHECKING

import can
import pytest
from rich.console import Console

from firmware_model.signals import GateCommand, Measurement
from hil.dashboard.app import LiveDashboard
from hil.link.bus import make_message, socketcan_available
from hil.link.frames import Heartbeat, NodeRole, NodeState

if TYPE_CHECKING:
    from collections.abc import Callable

    from hil.dashboard.snapshot import DashboardSnapshot
    from hil.link.codec import Codec

HIL = [sys.executable, "-m", "hil.cli.main"]


def _console(width: int = 100) -> Console:
    return Console(file=StringIO(), width=width, color_system=None, legacy_windows=False)


def _wait(dash: LiveDashboard, cond: Callable[[DashboardSnapshot], bool],
          timeout: float = 10.0) -> DashboardSnapshot:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        snap = dash.snapshot()
        if cond(snap):
            return snap
        time.sleep(0.02)
    raise AssertionError(f"condition not met within {timeout} s: {dash.snapshot()!r:.400}")


def _send_steps(bus: can.BusABC, codec: Codec, start: int, n: int) -> None:
    for k in range(start, start + n):
        bus.send(make_message(*codec.encode_measurement(Measurement(k & 0xFF, 96, -64, k))))
        bus.send(make_message(*codec.encode_command(GateCommand(k & 0xFF, (k % 2) * 7))))


@pytest.mark.timeout(60)
def test_notifier_on_a_virtual_bus_feeds_the_live_dashboard(codec: Codec) -> None:
    sender = can.Bus(interface="virtual", channel="hil-dash-test", ignore_config=True)
    monitor = can.Bus(interface="virtual", channel="hil-dash-test", ignore_config=True)
    console = _console()
    try:
        with LiveDashboard(codec, console=console, refresh_hz=20.0, title="virtual") as dash:
            assert not dash.quit_requested
            notifier = can.Notifier(monitor, [dash.feed], timeout=0.05)
            try:
                _send_steps(sender, codec, 0, 50)
                sender.send(make_message(*codec.encode_heartbeat(Heartbeat(
                    role=NodeRole.PLANT, state=NodeState.RUNNING, counter=0,
                    dbc_hash=codec.layout_hash & 0xFFFF))))
                snap = _wait(dash, lambda s: s.link.accepted >= 101)
                assert snap.i_a.value == pytest.approx(3.0)
                assert snap.i_b.value == pytest.approx(-2.0)
                assert snap.latency.count == 50
                assert snap.vector == 7
                assert snap.nodes[0].state is NodeState.RUNNING
                first = snap.link.accepted
                _send_steps(sender, codec, 50, 20)  # the state keeps moving
                _wait(dash, lambda s: s.link.accepted == first + 40)
            finally:
                notifier.stop()
    finally:
        sender.shutdown()
        monitor.shutdown()
    out = console.file.getvalue()
    assert "HIL dashboard · virtual" in out  # the last frame, printed on stop
    assert "+3.00 A" in out
    assert "plant    RUNNING" in out


@pytest.mark.timeout(30)
def test_keys_quit_pause_and_reset(codec: Codec) -> None:
    with LiveDashboard(codec, console=_console(), refresh_hz=50.0) as dash:
        for k in range(5):
            fid, data = codec.encode_measurement(Measurement(k, 0, 0, 0))
            dash.feed(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        _wait(dash, lambda s: s.link.accepted == 5)
        dash.handle_key("p")
        assert dash.paused
        _wait(dash, lambda s: s.link.accepted == 5)
        dash.handle_key("r")
        _wait(dash, lambda s: s.link.accepted == 0 and s.i_a.seen)
        dash.handle_key("p")
        assert not dash.paused
        assert not dash.quit_requested
        dash.handle_key("q")
        assert dash.quit_requested


@pytest.mark.timeout(30)
def test_paused_display_is_frozen_and_marked(codec: Codec) -> None:
    console = _console(80)
    with LiveDashboard(codec, console=console, refresh_hz=50.0) as dash:
        dash.handle_key("p")
        time.sleep(0.1)
        fid, data = codec.encode_measurement(Measurement(1, 320, 0, 0))
        dash.feed(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        _wait(dash, lambda s: s.i_a.seen)  # statistics keep running while paused
    out = console.file.getvalue()
    assert "PAUSED" in out
    assert "+10.00 A" not in out  # frozen before the frame arrived


def test_feed_drops_and_counts_beyond_the_backlog(codec: Codec) -> None:
    dash = LiveDashboard(codec, console=_console(), max_backlog=3)  # not started: no drain
    fid, data = codec.encode_measurement(Measurement(1, 0, 0, 0))
    for _ in range(5):
        dash.feed(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    assert dash.frames_fed == 3
    with dash:
        snap = _wait(dash, lambda s: s.link.received == 3)
    assert snap.dropped == 2


def test_no_tty_means_no_key_thread(codec: Codec) -> None:
    with LiveDashboard(codec, console=_console()) as dash:
        assert dash._key_thread is None
        assert dash._tty_saved is None


@pytest.mark.timeout(120)
def test_cli_dashboard_on_the_embedded_hub_shows_live_frames(codec: Codec) -> None:
    from hil.link.hub import EmbeddedHub

    with EmbeddedHub() as hub:
        proc = subprocess.Popen(
            [*HIL, "dashboard", "-i", "remote", "-c", hub.channel, "--duration", "6"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        bus = can.Bus(interface="remote", channel=hub.channel, ignore_config=True)
        try:
            t_end = time.monotonic() + 60.0  # send until the dashboard exits (--duration)
            k = 0
            while time.monotonic() < t_end and proc.poll() is None:
                _send_steps(bus, codec, k, 10)
                bus.send(make_message(*codec.encode_heartbeat(Heartbeat(
                    role=NodeRole.FIRMWARE, state=NodeState.RUNNING, counter=(k // 10) & 0xFF,
                    dbc_hash=codec.layout_hash & 0xFFFF))))
                k += 10
                time.sleep(0.02)
        finally:
            bus.shutdown()
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert "HIL dashboard" in out
    assert "firmware RUNNING" in out
    assert "+3.00 A" in out
    assert re.search(r"meas \d{2,}", out)  # a rate, not "stale"
    assert "lost 0  dup 0  ooo 0  corrupt 0" in out


@pytest.mark.skipif(socketcan_available(), reason="interface auto resolves to vcan0 here")
def test_cli_dashboard_auto_without_socketcan_points_to_hil_hub() -> None:
    proc = subprocess.run([*HIL, "dashboard", "--duration", "1"], capture_output=True,
                          text=True, timeout=60, check=False)
    assert proc.returncode == 2
    assert "hil hub" in proc.stderr
