"""The arming interlock goes by what the bus is, not by its name.

The physical-bus cases run inside a private network namespace (``unshare -rn``: a user
namespace maps us to root there, only ``lo`` exists and nothing leaves it): a real
python-can-remote server on 127.0.0.1 fronting ``udp_multicast`` (a non-virtual backend,
multicast on ``lo`` only), and a veth link named ``vcan1``. udp_multicast never runs in the
main namespace.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import can
import pytest

from hil.errors import ConfigError
from hil.link.bus import BusKind, identify_bus, require_armed
from hil.link.hub import EmbeddedHub

ROOT = Path(__file__).resolve().parents[2]
FOC = ROOT / "bench_configs" / "paper_foc.toml"
PY = sys.executable
HIL = f"{PY} -m hil.cli.main"


def _netns_available() -> bool:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    proc = subprocess.run(["unshare", "-rn", "ip", "link", "set", "lo", "up"],
                          capture_output=True, check=False)
    return proc.returncode == 0


needs_netns = pytest.mark.skipif(not _netns_available(),
                                 reason="needs unprivileged user + network namespaces")


def _in_netns(script: str, tmp_path: Path, timeout: float = 240.0) -> dict[str, object]:
    """Run ``script`` (sh) in a fresh private network namespace; it writes result.json."""
    full = ("set -e\nip link set lo up\nip route add 224.0.0.0/4 dev lo\n"
            f"cd {ROOT}\n{script}\n")
    proc = subprocess.run(["unshare", "-rn", "sh", "-c", full], capture_output=True, text=True,
                          timeout=timeout, check=False, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    result: dict[str, object] = json.loads((tmp_path / "result.json").read_text())
    return result


def _record(name: str, cmd: str, tmp: Path) -> str:
    """sh lines: run ``cmd``, keep its exit code and stderr as result[name]."""
    return (f"set +e\n{cmd} > {tmp}/{name}.out 2> {tmp}/{name}.err\n"
            f"echo $? > {tmp}/{name}.rc\nset -e\n")


def _collect(names: list[str], tmp: Path) -> str:
    return (f"{PY} -c \"import json,pathlib; p=pathlib.Path('{tmp}'); json.dump("
            "{n: [int((p/(n+'.rc')).read_text()), (p/(n+'.err')).read_text()] for n in "
            f"{names!r}}}, open(p/'result.json','w'))\"\n")


def test_embedded_hub_identifies_itself() -> None:
    with EmbeddedHub() as hub:
        bus = can.Bus(interface="remote", channel=hub.channel, ignore_config=True)
        try:
            identity = identify_bus("remote", hub.channel, bus)
            assert identity.kind is BusKind.EMBEDDED_HUB
            # accepted without --arm
            require_armed("remote", hub.channel, bus, armed=False, what="frames")
        finally:
            bus.shutdown()


def test_names_alone_prove_nothing() -> None:
    # a remote bus nobody asked, a vcan-looking name that does not exist, an adapter
    assert identify_bus("remote", "ws://127.0.0.1:1/").kind is BusKind.PHYSICAL
    assert identify_bus("socketcan", "vcan-none-such").kind is BusKind.PHYSICAL
    with pytest.raises(ConfigError, match="--arm"):
        require_armed("pcan", "PCAN_USBBUS1", None, armed=False, what="gate vectors")
    assert require_armed("pcan", "PCAN_USBBUS1", None, armed=True, what="x").kind \
        is BusKind.PHYSICAL


@needs_netns
@pytest.mark.timeout(300)
def test_remote_server_fronting_a_physical_backend_needs_arm(tmp_path: Path) -> None:
    port = 54711  # a private namespace: no other process can hold it
    url = f"ws://127.0.0.1:{port}/"
    bus = f"-i remote -c {url}"
    names = ["plant", "firmware", "probe", "bench", "probe_armed"]
    script = (
        f"{PY} -m can_remote -i udp_multicast -c 239.74.163.2 -H 127.0.0.1 -p {port} "
        f"> {tmp_path}/server.log 2>&1 &\nSERVER=$!\n"
        f"{PY} -c \"import socket,time\nfor _ in range(300):\n try:\n"
        f"  socket.create_connection(('127.0.0.1',{port}),1).close(); break\n"
        " except OSError: time.sleep(0.1)\"\n"
        + _record("plant", f"{HIL} plant {FOC} {bus} --out {tmp_path}/p", tmp_path)
        + _record("firmware", f"{HIL} firmware {FOC} {bus} --out {tmp_path}/f", tmp_path)
        + _record("probe", f"{HIL} probe {bus} --count 20", tmp_path)
        + _record("bench", f"{HIL} bench {FOC} {bus} --duration 0.002 --out {tmp_path}/b "
                  "--no-progress", tmp_path)
        + _record("probe_armed", f"{HIL} probe {bus} --count 50 --arm --out "
                  f"{tmp_path}/probe.json", tmp_path)
        + _collect(names, tmp_path) + "kill $SERVER || true\n")
    result = _in_netns(script, tmp_path)
    for name in ("plant", "firmware", "probe", "bench"):
        rc, err = result[name]  # type: ignore[misc]
        assert rc == 2, (name, err)
        # udp_multicast's bus reports channel_info 'unknown': not the hub, so physical
        assert "not a virtual bus (server reports" in err, (name, err)
        assert "not the embedded hub" in err
        assert "--arm" in err
    assert not (tmp_path / "p" / "plant_log.npz").exists()  # refused before running
    rc, err = result["probe_armed"]  # type: ignore[misc]
    # armed, the same server carries the echo round trip (exit 3 = some pings outlived the
    # reply timeout on this loaded machine: still answered frames, not a refusal)
    assert rc in {0, 3}, err
    probe = json.loads((tmp_path / "probe.json").read_text())
    assert probe["count"] - probe["lost"] > 0


@needs_netns
@pytest.mark.timeout(200)
def test_a_vcan_name_on_a_link_that_is_not_vcan_is_refused(tmp_path: Path) -> None:
    names = ["plant", "probe", "bench"]
    bus = "-i socketcan -c vcan1"
    script = (
        "ip link add veth0 type veth peer name vcan1\nip link set vcan1 up\n"
        + _record("plant", f"{HIL} plant {FOC} {bus} --out {tmp_path}/p", tmp_path)
        + _record("probe", f"{HIL} probe {bus} --count 5", tmp_path)
        + _record("bench", f"{HIL} bench {FOC} {bus} --out {tmp_path}/b --no-progress",
                  tmp_path)
        + _collect(names, tmp_path))
    result = _in_netns(script, tmp_path)
    for name in names:
        rc, err = result[name]  # type: ignore[misc]
        assert rc == 2, (name, err)
        assert "kernel link kind of vcan1 is 'veth', not 'vcan'" in err, (name, err)
