"""Arming on a real kernel with CAN: vcan0 is accepted by the kernel's word, a link merely
*named* vcan is not.

A ``vxcan`` tunnel is a real SocketCAN device (ARPHRD_CAN, python-can opens it like vcan0)
whose frames come out of its peer, which may sit in another namespace or be routed onto a
physical bus: named ``vcan97`` it is exactly what a name rule would wave through.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from hil.link.bus import BusKind, identify_bus, require_armed

pytestmark = pytest.mark.vcan

ROOT = Path(__file__).resolve().parents[2]
FOC = ROOT / "bench_configs" / "paper_foc.toml"
HIL = [sys.executable, "-m", "hil.cli.main"]
FAKE = "vcan97"


def test_real_vcan_is_accepted_without_arm(vcan_channel: str) -> None:
    identity = identify_bus("socketcan", vcan_channel)
    assert identity.kind is BusKind.VCAN, identity
    require_armed("socketcan", vcan_channel, None, armed=False, what="frames")


def _make_fake_vcan() -> str:
    """Create a link named vcan97 that is not vcan; return its kernel kind."""
    subprocess.run(["modprobe", "vxcan"], capture_output=True, check=False)
    for kind, extra in (("vxcan", ["peer", "name", "vxpeer97"]),
                        ("veth", ["peer", "name", "vepeer97"]), ("dummy", [])):
        proc = subprocess.run(["ip", "link", "add", "name", FAKE, "type", kind, *extra],
                              capture_output=True, text=True, check=False)
        if proc.returncode == 0:
            subprocess.run(["ip", "link", "set", "up", "dev", FAKE], check=False)
            return kind
    pytest.fail(f"this kernel lets us make no link named {FAKE} (vxcan, veth, dummy)")


@pytest.mark.timeout(600)
def test_a_vcan_named_link_of_another_kind_is_refused(tmp_path: Path) -> None:
    kind = _make_fake_vcan()
    procs: dict[str, subprocess.Popen[str]] = {}
    try:
        assert identify_bus("socketcan", FAKE).kind is BusKind.PHYSICAL
        # both commands at once: each is an interpreter start-up (tens of seconds inside the
        # emulated VM) that must refuse before it opens the link
        for sub in ("plant", "probe"):
            args = [sub, str(FOC), "--out", str(tmp_path / sub)] if sub == "plant" else [sub]
            procs[sub] = subprocess.Popen([*HIL, *args, "-i", "socketcan", "-c", FAKE],
                                          stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                          text=True)
        for sub, proc in procs.items():
            _, err = proc.communicate(timeout=300)
            assert proc.returncode == 2, (sub, err)
            assert f"kernel link kind of {FAKE} is '{kind}', not 'vcan'" in err, sub
            assert "--arm" in err
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        subprocess.run(["ip", "link", "del", "dev", FAKE], capture_output=True, check=False)
