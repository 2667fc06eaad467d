"""`hil drive` on a real SocketCAN vcan0 with canopen's BaseNode402 as the master (in the CI
VM): NMT, the CiA 402 states, quick stop, a scheduled over-current fault with its EMCY."""

from __future__ import annotations

import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import canopen
import pytest

pytestmark = [pytest.mark.vcan, pytest.mark.timeout(900)]

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "bench_configs" / "paper_mpc_position_designed.toml"
EDS = ROOT / "dbc" / "hil_drive.eds"
HIL = [sys.executable, "-m", "hil.cli.main"]
NODE = 9


def test_base_node_402_over_vcan(vcan_channel: str, tmp_path: Path) -> None:
    config = tmp_path / "tripping.toml"
    config.write_text(CONFIG.read_text().replace(
        'scenario = "scenarios/', f'scenario = "{CONFIG.parent}/scenarios/')
        + "\n[safety]\ni_trip = 20.0\n")
    network = canopen.Network()
    network.connect(interface="socketcan", channel=vcan_channel)
    node = canopen.BaseNode402(NODE, str(EDS))
    network.add_node(node)
    emcy: list[bytes] = []
    network.subscribe(0x80 + NODE, lambda _i, data, _t: emcy.append(bytes(data)))
    drive = subprocess.Popen(
        [*HIL, "drive", str(config), "--node-id", str(NODE), "-i", "socketcan", "-c",
         vcan_channel, "--sync-clock", "--fault", "load_impulse@0.1+0.01:torque=2.5",
         "--out", str(tmp_path / "drive")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        node.nmt.wait_for_heartbeat(600)
        node.setup_402_state_machine()
        node.nmt.state = "OPERATIONAL"
        node.check_statusword(timeout=5.0)
        for target in ("READY TO SWITCH ON", "SWITCHED ON", "OPERATION ENABLED",
                       "SWITCHED ON", "SWITCH ON DISABLED", "OPERATION ENABLED",
                       "QUICK STOP ACTIVE"):
            node.state = target
            assert node.state == target
        node.sdo[0x605A].raw = 6  # stay in QUICK STOP ACTIVE; enable operation returns
        node.controlword = 0x0F
        deadline = time.monotonic() + 10
        while node.state != "OPERATION ENABLED" and time.monotonic() < deadline:
            node.check_statusword(timeout=1.0)
        assert node.state == "OPERATION ENABLED"
        for _ in range(200):  # 0.2 s of SYNCs: the 2.5 N*m impulse at 0.1 s trips 20 A
            network.send_message(0x80, b"")
            time.sleep(0.01)
        deadline = time.monotonic() + 30
        while node.state != "FAULT" and time.monotonic() < deadline:
            node.check_statusword(timeout=1.0)
        assert node.state == "FAULT"
        assert struct.unpack_from("<HB", emcy[0]) == (0x2310, 0x03)
        assert node.sdo[0x603F].raw == 0x2310
        node.controlword = 0x80
        deadline = time.monotonic() + 10
        while node.state != "SWITCH ON DISABLED" and time.monotonic() < deadline:
            node.check_statusword(timeout=1.0)
        assert node.state == "SWITCH ON DISABLED"
    finally:
        drive.send_signal(signal.SIGINT)
        _, err = drive.communicate(timeout=120)
        network.disconnect()
    assert drive.returncode == 130, err
