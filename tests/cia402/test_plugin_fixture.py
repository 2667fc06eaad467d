"""The pytest plugin's ``hil_drive`` fixture: a test talks to a real `hil drive` over CANopen."""

from __future__ import annotations

import can
import canopen

from tests.cia402.master import CONFIG


def test_hil_drive_fixture_starts_a_cia402_node_a_master_can_read(hil_drive) -> None:
    drive = hil_drive(CONFIG, node_id=12, sync_clock=True)
    network = canopen.Network(can.Bus(**drive.bus))
    network.connect()
    try:
        node = canopen.RemoteNode(12, drive.eds)
        network.add_node(node)
        node.nmt.wait_for_heartbeat(300)
        assert node.sdo[0x1000].raw == 0x00020192
        assert node.sdo[0x6502].raw == 0x3A5  # pp, pv, hm, csp, csv, cst
    finally:
        network.disconnect()
    assert drive.stop() == 130
    assert (drive.out / "canopen.json").is_file()
