"""A running `hil drive` (its own process) on a hub of the test's own, and a CANopen master."""

from __future__ import annotations

from typing import TYPE_CHECKING

import can
import canopen
import pytest

from tests.cia402.master import CONFIG, EDS, NODE, DriveProcess

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator
    from pathlib import Path


@pytest.fixture
def start_drive(fresh_hub: str, tmp_path: Path) -> Iterator[Callable[..., DriveProcess]]:
    """Start `hil drive` processes on the test's hub (stopped at the end)."""
    started: list[DriveProcess] = []

    def start(*args: str, name: str = "drive", config: Path = CONFIG) -> DriveProcess:
        d = DriveProcess(fresh_hub, tmp_path / name, *args, config=config)
        started.append(d)
        return d

    yield start
    for d in started:
        d.stop()


@pytest.fixture
def master(fresh_hub: str) -> Iterator[tuple[canopen.Network, Callable[[], canopen.BaseNode402]]]:
    """A canopen Network on the hub and a factory of the BaseNode402 of node NODE (made
    once the drive's boot-up has been seen)."""
    network = canopen.Network(can.Bus(interface="remote", channel=fresh_hub))
    network.connect()

    def node() -> canopen.BaseNode402:
        n = canopen.BaseNode402(NODE, str(EDS))
        # the library's defaults (0.2 s for a TPDO, 0.4 s per transition) assume a drive
        # alone on its CPU; on a shared 2-core CI host a frame can take longer to come
        n.TIMEOUT_CHECK_TPDO = 1.0
        n.TIMEOUT_SWITCH_STATE_SINGLE = 2.0
        n.TIMEOUT_SWITCH_STATE_FINAL = 6.0
        n.TIMEOUT_SWITCH_OP_MODE = 2.0
        network.add_node(n)
        n.nmt.wait_for_heartbeat(120)  # booted (its boot-up may have come first)
        return n

    yield network, node
    network.disconnect()
