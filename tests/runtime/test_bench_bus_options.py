"""`hil bench`'s bus options reach both node processes; bad bus names fail at once."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import can
import pytest

from hil.link.codec import Codec
from hil.link.hub import EmbeddedHub
from hil.link.hub_server import hub_options
from tests.shipped import config_text

HIL = [sys.executable, "-m", "hil.cli.main"]
ROOT = Path(__file__).resolve().parents[2]
FOC = ROOT / "bench_configs" / "paper_foc.toml"

TIMING = ("f_clock=80000000", "nom_brp=1", "nom_tseg1=119", "nom_tseg2=40", "nom_sjw=40",
          "data_brp=1", "data_tseg1=29", "data_tseg2=10", "data_sjw=10")
"""python-can's own --timing example: 500 kbit/s nominal, 2 Mbit/s data at 80 MHz."""
PLANT_SENDS = {"Measurement", "PlantHeartbeat", "PlantTruthPosition", "PlantTruthCurrent"}
FIRMWARE_SENDS = {"PwmCommand", "FirmwareHeartbeat", "FirmwareTelemetryPosition",
                  "FirmwareTelemetrySpeed", "FirmwareTelemetryStep"}


def _hil(*args: str, timeout: float = 240.0, env: dict[str, str] | None = None,
         ) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*HIL, *args], capture_output=True, text=True, timeout=timeout,
                          check=False, cwd=ROOT, env=env)


@pytest.mark.timeout(300)
def test_fd_bitrates_and_kwargs_take_effect_in_both_nodes(tmp_path: Path) -> None:
    out, log = tmp_path / "run", tmp_path / "bus.blf"
    proc = _hil("bench", str(FOC), "--duration", "0.004", "--out", str(out), "--no-progress",
                "--log", str(log), "--fd", "-b", "500000", "--data-bitrate", "2000000",
                "--bus-kwargs", "rx_queue_size=100000", "preserve_timestamps=True",
                "--timing", *TIMING)
    assert proc.returncode == 0, proc.stderr
    codec = Codec(node_id=1)
    seen = set()
    for msg in can.LogReader(str(log)):
        name = codec.names[msg.arbitration_id]
        seen.add(name)
        # the FD and bit-rate-switch flags as each node put them on the bus
        assert msg.is_fd, name
        assert msg.bitrate_switch, name
    assert PLANT_SENDS <= seen
    assert FIRMWARE_SENDS <= seen
    states = {node: json.loads((out / "nodes" / f"{node}_bus.json").read_text())
              for node in ("plant", "firmware")}
    # both children got the parent's merged settings, unchanged
    assert states["plant"]["settings"] == states["firmware"]["settings"]
    assert states["plant"]["settings"]["kwargs"] == [["preserve_timestamps", True],
                                                     ["rx_queue_size", 100000]]
    for node, state in states.items():
        # what the hub's bus object opened for this node reports about itself
        opened = hub_options(state["channel_info"])
        assert opened["protocol"] == "CAN_FD", node
        assert opened["bitrate"] == "500000", node
        assert opened["data_bitrate"] == "2000000", node
        assert opened["rx_queue_size"] == "100000", node
        assert opened["preserve_timestamps"] == "True", node
        assert opened["timing"] == "/".join(t.replace("=", ":") for t in TIMING), node


@pytest.mark.parametrize(("args", "message"), [
    (["--bus-kwargs", "bogus=1"], "bogus not taken by HubBus"),
    (["-i", "virtual"], "interface 'virtual' connects buses inside one process only"),
    (["-i", "Socketcan"], "did you mean 'socketcan'?"),
    (["-i", "auto", "-c", "can0"], "interface 'auto' with channel 'can0'"),
    (["--data-bitrate", "2000000"], "without CAN FD"),
    (["--timing", "f_clock=8000000", "brp=1", "tseg1=5", "tseg2=2", "sjw=1", "nof_samples=1",
      "--bus-kwargs", "x=1"], "x not taken by HubBus"),
])
def test_bad_bus_options_are_refused_at_once(args: list[str], message: str,
                                             tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = _hil("bench", str(FOC), "--out", str(out), "--no-progress", *args, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (out / "nodes").exists()  # no node was started


def test_a_misspelt_interface_in_the_config_names_the_file(tmp_path: Path) -> None:
    config = tmp_path / "c.toml"
    config.write_text(config_text(FOC).replace(
        'interface = "auto"', 'interface = "Socketcan"'), encoding="utf-8")
    proc = _hil("check", str(config), timeout=60)
    assert proc.returncode == 2
    assert f"{config}: [bus] interface: unknown CAN interface 'Socketcan'" in proc.stderr
    assert "did you mean 'socketcan'?" in proc.stderr


@pytest.mark.timeout(200)
def test_use_python_can_config_takes_interface_and_channel_like_python_can(
        tmp_path: Path) -> None:
    with EmbeddedHub() as hub:
        home = tmp_path / "home"
        home.mkdir()
        (home / ".canrc").write_text(f"[default]\ninterface = remote\nchannel = {hub.channel}\n",
                                     encoding="utf-8")
        env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
        env["HOME"] = str(home)
        result = tmp_path / "probe.json"
        proc = _hil("probe", "--use-python-can-config", "--count", "20", "--out", str(result),
                    env=env, timeout=120)
        assert proc.returncode in {0, 3}, proc.stderr
        probe = json.loads(result.read_text())
        assert (probe["interface"], probe["channel"]) == ("remote", hub.channel)  # ~/.canrc
        # CAN_* variables come before the file, as in python-can
        env["CAN_CHANNEL"] = "ws://127.0.0.1:1/"
        proc = _hil("probe", "--use-python-can-config", "--count", "5", env=env, timeout=60)
        assert proc.returncode == 3
        assert "ws://127.0.0.1:1/" in proc.stderr
        # without the flag python-can's config is ignored: auto (an embedded hub of its own)
        del env["CAN_CHANNEL"]
        proc = _hil("probe", "--count", "20", "--out", str(result), env=env, timeout=120)
        assert proc.returncode in {0, 3}, proc.stderr
        assert json.loads(result.read_text())["channel"] != hub.channel
