"""A BaseNode402 master against `hil drive` on a bus of its own (vcan0, udp_multicast).

:func:`run` starts `hil drive` on the given python-can bus, walks the CiA 402 states from
the master, schedules an over-current trip and resets it, and returns what it saw. The
vcan test (inside the VM) calls it; the udp_multicast test runs this module as a script
inside a private network namespace, where both the drive and the master must live::

    python -m tests.cia402.remote_master --interface udp_multicast --channel 239.74.163.3 \\
        --out DIR --arm
"""

from __future__ import annotations

import argparse
import json
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import can
import canopen

from hil.cli.move_canopen import deaf_to_own_rpdos
from tests.cia402.master import CONFIG, EDS, HIL

WALK = ("READY TO SWITCH ON", "SWITCHED ON", "OPERATION ENABLED", "SWITCHED ON",
        "SWITCH ON DISABLED", "OPERATION ENABLED", "QUICK STOP ACTIVE")
"""The states the master asks for, in order (BaseNode402 finds each path)."""

STATES_SEEN = ["SWITCH ON DISABLED", "READY TO SWITCH ON", "SWITCHED ON", "OPERATION ENABLED",
               "SWITCHED ON", "SWITCH ON DISABLED", "OPERATION ENABLED", "QUICK STOP ACTIVE",
               "OPERATION ENABLED", "FAULT", "SWITCH ON DISABLED"]
"""What the drive reports to :func:`run`: the start, the walk, back from quick stop, the
trip, the reset (written out, not derived from :data:`WALK`)."""


def assert_walked_tripped_and_reset(seen: dict[str, Any]) -> None:
    """Assert what :func:`run` returned, whatever the bus: the drive ended on SIGINT (130),
    every state of :data:`STATES_SEEN` in order, the over-current EMCY (code 0x2310, error
    register: generic + current) then the error reset's, the trip within 20 SYNCs (1 ms
    each: the 2.5 N*m impulse at 2 ms crosses 20 A within a few ms), and 0x603F."""
    assert seen["returncode"] == 130, seen["stderr"]
    assert seen["states"] == STATES_SEEN
    assert seen["emcy"] == [[0x2310, 0x03], [0, 0]]
    assert seen["syncs_to_fault"] <= 20
    assert seen["error_code"] == 0x2310


def tripping_config(out: Path) -> Path:
    """The paper config with a 20 A over-current trip of the power stage."""
    path = out / "tripping.toml"
    path.write_text(CONFIG.read_text().replace(
        'scenario = "scenarios/', f'scenario = "{CONFIG.parent}/scenarios/')
        + "\n[safety]\ni_trip = 20.0\n")
    return path


def _until(node: canopen.BaseNode402, state: str, seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while node.state != state and time.monotonic() < deadline:
        try:
            node.check_statusword(timeout=1.0)  # type: ignore[no-untyped-call]
        except RuntimeError:  # no TPDO within the second: ask again
            continue


def run(interface: str, channel: str, out: Path, *, node_id: int = 9, arm: bool = False,
        boot_timeout: float = 300.0, slack: float = 1.0) -> dict[str, Any]:
    """Drive, walk, trip, reset; the states reached, the EMCY frames, the drive's exit.

    ``slack`` scales the master's timeouts (SDO answer, state changes): 10 inside the
    emulated CI VM, where every process runs about that much slower."""
    out.mkdir(parents=True, exist_ok=True)
    seen: dict[str, Any] = {"states": [], "emcy": []}
    network = canopen.Network(can.Bus(interface=interface, channel=channel))
    network.connect()
    node = canopen.BaseNode402(node_id, str(EDS))
    node.TIMEOUT_CHECK_TPDO = 1.0 * slack  # a shared 2-core host (tests/cia402/conftest.py)
    node.TIMEOUT_SWITCH_STATE_SINGLE = 2.0 * slack
    node.TIMEOUT_SWITCH_STATE_FINAL = 6.0 * slack
    node.TIMEOUT_SWITCH_OP_MODE = 2.0 * slack
    node.sdo.RESPONSE_TIMEOUT *= slack
    network.add_node(node)
    network.subscribe(0x80 + node_id, lambda _i, data, _t: seen["emcy"].append(bytes(data)))
    started = time.monotonic()
    drive = subprocess.Popen(
        [*HIL, "drive", str(tripping_config(out)), "--node-id", str(node_id), "-i", interface,
         "-c", channel, "--sync-clock", "--fault", "load_impulse@0.002+0.01:torque=2.5",
         "--out", str(out / "drive"), *(["--arm"] if arm else [])],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        node.nmt.wait_for_heartbeat(boot_timeout)
        seen["boot_s"] = time.monotonic() - started
        node.setup_402_state_machine()  # type: ignore[no-untyped-call]
        deaf_to_own_rpdos(node)  # udp_multicast echoes the master's frames back to it
        node.nmt.state = "OPERATIONAL"
        node.check_statusword(timeout=5.0)  # type: ignore[no-untyped-call]
        seen["states"].append(node.state)
        seen["ready_s"] = time.monotonic() - started
        for target in WALK:
            try:
                node.state = target
            except RuntimeError as exc:
                raise RuntimeError(f"{node.state} -> {target}: {exc}") from exc
            seen["states"].append(node.state)
        node.sdo[0x605A].raw = 6  # stay in QUICK STOP ACTIVE; enable operation returns (16)
        node.controlword = 0x0F
        _until(node, "OPERATION ENABLED", 10 * slack)
        seen["states"].append(node.state)
        # SYNCs in lockstep with the drive: each SDO answer comes after that SYNC's physics
        # (one notifier thread, frames in order), so no backlog of SYNCs builds up where the
        # physics is slow (plain Python under the VM's emulation: tens of ms per step)
        syncs = 0
        while syncs < 200:  # the 2.5 N*m impulse at 2 ms needs 35 A: trips 20 A
            syncs += 1
            network.send_message(0x80, b"")
            if node.sdo[0x6041].raw & 0x4F == 0x08:  # FAULT
                break
        seen["syncs_to_fault"] = syncs
        _until(node, "FAULT", 10 * slack)
        seen["states"].append(node.state)
        seen["error_code"] = node.sdo[0x603F].raw
        node.controlword = 0x80  # fault reset: the rising edge of bit 7
        _until(node, "SWITCH ON DISABLED", 10 * slack)
        seen["states"].append(node.state)
        seen["done_s"] = time.monotonic() - started
    finally:
        drive.send_signal(signal.SIGINT)
        try:
            _, err = drive.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            drive.kill()
            _, err = drive.communicate()
        network.disconnect()
    seen["returncode"] = drive.returncode
    seen["stderr"] = err[-2000:]
    seen["emcy"] = [list(struct.unpack_from("<HB", e)) for e in seen["emcy"]]
    return seen


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--interface", required=True)
    parser.add_argument("--channel", required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--arm", action="store_true")
    args = parser.parse_args()
    result = run(args.interface, args.channel, args.out, arm=args.arm)
    json.dump(result, sys.stdout)


if __name__ == "__main__":
    main()
