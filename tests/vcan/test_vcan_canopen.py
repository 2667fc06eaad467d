"""`hil drive` on a real SocketCAN vcan0 with canopen's BaseNode402 as the master (in the CI
VM): NMT, the CiA 402 states, quick stop and back, a scheduled over-current fault with its
EMCY frame and 0x603F, and the fault reset (the sequence of :mod:`tests.cia402.remote_master`,
which tests/cia402/test_udp_canopen.py runs over udp_multicast)."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

import pytest

from tests.cia402.remote_master import assert_walked_tripped_and_reset, run

if TYPE_CHECKING:
    from pathlib import Path

pytestmark = [pytest.mark.vcan, pytest.mark.timeout(1200)]


def test_base_node_402_over_vcan(vcan_channel: str, timing_slack: float,
                                 tmp_path: Path) -> None:
    seen = run("socketcan", vcan_channel, tmp_path, slack=timing_slack, boot_timeout=600)
    # start-up and run times, for the VM's budget (printed with -s, and in a failure)
    print(f"vcan canopen: heartbeat after {seen.get('boot_s', -1):.1f} s, master ready "
          f"{seen.get('ready_s', -1):.1f} s, done {seen.get('done_s', -1):.1f} s",
          file=sys.stderr)
    assert_walked_tripped_and_reset(seen)
