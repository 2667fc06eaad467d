"""`hil drive` and a BaseNode402 master over python-can's udp_multicast, in a private netns.

udp_multicast never runs in the main namespace here (its packets would leave on eth0): the
master script (:mod:`tests.cia402.remote_master`, which starts `hil drive` itself) runs
under ``unshare -n`` with only the loopback up and multicast routed on it, as
``tests/runtime/test_netns_udp.py`` does. Skipped where a network namespace cannot be made.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from typing import TYPE_CHECKING

import pytest

from tests.cia402.master import ROOT

if TYPE_CHECKING:
    from pathlib import Path

GROUP = "239.74.163.3"
SETUP = "ip link set lo up && ip route add 224.0.0.0/4 dev lo"


def _netns_possible() -> bool:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    try:
        proc = subprocess.run(["unshare", "-n", "sh", "-c", SETUP], capture_output=True,
                              timeout=20, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return proc.returncode == 0


pytestmark = [pytest.mark.skipif(not _netns_possible(),
                                 reason="no private network namespace (unshare -n) here"),
              pytest.mark.timeout(600)]


def _in_netns(*args: str) -> subprocess.CompletedProcess[str]:
    cmd = ["unshare", "-n", "sh", "-c", SETUP + ' && exec "$@"', "sh", sys.executable, *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=500, check=False,
                          cwd=ROOT)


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
    assert seen["returncode"] == 130, seen["stderr"]
    assert seen["states"] == ["SWITCH ON DISABLED", "READY TO SWITCH ON", "SWITCHED ON",
                              "OPERATION ENABLED", "SWITCHED ON", "SWITCH ON DISABLED",
                              "OPERATION ENABLED", "QUICK STOP ACTIVE", "OPERATION ENABLED",
                              "FAULT", "SWITCH ON DISABLED"]
    # the over-current EMCY (code, error register: generic + current), then the error reset
    assert seen["emcy"] == [[0x2310, 0x03], [0, 0]]
    assert seen["syncs_to_fault"] <= 20  # 1 ms per SYNC: the trip within 2 + a few ms
    assert seen["error_code"] == 0x2310
    report = json.loads((tmp_path / "drive" / "canopen.json").read_text())
    path = [t["to"] for t in report["transitions"]]
    assert path[-3:] == ["FAULT_REACTION_ACTIVE", "FAULT", "SWITCH_ON_DISABLED"]
