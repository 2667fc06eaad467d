"""`hil drive` and a BaseNode402 master over python-can's udp_multicast, in a private netns.

udp_multicast never runs in the main namespace here (its packets would leave on eth0): the
master script (:mod:`tests.cia402.remote_master`, which starts `hil drive` itself) runs
under ``unshare -n`` with only the loopback up and multicast routed on it (:mod:`tests.netns`,
as ``tests/runtime/test_netns_udp.py``). Skipped where a network namespace cannot be made.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import pytest

from tests.cia402.master import ROOT
from tests.cia402.remote_master import assert_walked_tripped_and_reset
from tests.netns import needs_netns, run_python_in_netns

if TYPE_CHECKING:
    import subprocess
    from pathlib import Path

GROUP = "239.74.163.3"

pytestmark = [needs_netns, pytest.mark.timeout(600)]


def _in_netns(*args: str) -> subprocess.CompletedProcess[str]:
    return run_python_in_netns(*args, timeout=500, cwd=ROOT)


def test_base_node_402_over_udp_multicast(tmp_path: Path) -> None:
    # udp_multicast is physical to the arming interlock: the drive refuses it without --arm
    refused = _in_netns("-m", "hil.cli.main", "drive", str(ROOT / "bench_configs" /
                        "paper_mpc_position_designed.toml"), "--node-id", "9",
                        "-i", "udp_multicast", "-c", GROUP, "--duration", "1")
    assert refused.returncode == 2, refused.stdout + refused.stderr
    assert "--arm" in refused.stderr
    proc = _in_netns("-m", "tests.cia402.remote_master", "--interface", "udp_multicast",
                     "--channel", GROUP, "--out", str(tmp_path), "--arm")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    seen = json.loads(proc.stdout)
    assert_walked_tripped_and_reset(seen)
    report = json.loads((tmp_path / "drive" / "canopen.json").read_text())
    path = [t["to"] for t in report["transitions"]]
    assert path[-3:] == ["FAULT_REACTION_ACTIVE", "FAULT", "SWITCH_ON_DISABLED"]
