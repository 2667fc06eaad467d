"""Recordings are finalised however a run ends, and the single nodes record too."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from hil.link.codec import Codec
from hil.link.hub import EmbeddedHub

HIL = [sys.executable, "-m", "hil.cli.main"]
ROOT = Path(__file__).resolve().parents[2]
FOC = ROOT / "bench_configs" / "paper_foc.toml"
SUMMARY = re.compile(r"^(plant|firmware): (\d+) steps, (\d+) frames sent, (\d+) received "
                     r"\((\d+) bad\), faults (\S+), ended: (.+?)(?:, (\d+) frames recorded "
                     r"to (.+))?$", re.MULTILINE)


@pytest.mark.timeout(300)
@pytest.mark.parametrize("suffix", [".blf", ".mf4"])
def test_ctrl_c_finalises_the_recording(suffix: str, tmp_path: Path) -> None:
    out, log = tmp_path / "bench", tmp_path / f"bus{suffix}"
    err_path = tmp_path / "stderr.txt"
    with err_path.open("w") as err_file:
        proc = subprocess.Popen([*HIL, "bench", str(FOC), "--duration", "5", "--out", str(out),
                                 "--no-progress", "--log", str(log)],
                                stdout=subprocess.DEVNULL, stderr=err_file,
                                start_new_session=True)
    deadline = time.monotonic() + 200
    while "nodes running" not in err_path.read_text() and time.monotonic() < deadline:
        assert proc.poll() is None, err_path.read_text()
        time.sleep(0.1)
    time.sleep(1.5)
    os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C: the whole process group
    proc.wait(timeout=120)
    stderr = err_path.read_text()
    nodes = "".join(p.read_text() for p in sorted((out / "nodes").glob("*.log")))
    assert proc.returncode == 130, stderr + nodes
    assert "I/O operation on closed file" not in stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert (out / "timing.json").is_file()
    frames = list(can.LogReader(str(log)))  # a finalised file: BLF/MF4 index written
    assert len(frames) == sum(metrics["bus"]["frames"].values()) > 0


@pytest.mark.timeout(300)
def test_plant_and_firmware_record_and_summarise(tmp_path: Path) -> None:
    with EmbeddedHub() as hub:
        bus = ["-i", "remote", "-c", hub.channel]
        common = [str(FOC), "--duration", "0.003", *bus]
        fw = subprocess.Popen([*HIL, "firmware", *common, "--out", str(tmp_path / "fw"),
                               "--log", str(tmp_path / "fw.asc")],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        plant = subprocess.run([*HIL, "plant", *common, "--out", str(tmp_path / "plant"),
                                "--log", str(tmp_path / "plant.blf")],
                               capture_output=True, text=True, timeout=240, check=False)
        _fw_out, fw_err = fw.communicate(timeout=120)
    assert plant.returncode == 0, plant.stderr
    assert fw.returncode == 0, fw_err
    codec = Codec(node_id=1)
    period = 1e-4  # paper_foc: one 10 kHz PWM period per measurement
    for role, err, log in (("plant", plant.stderr, tmp_path / "plant.blf"),
                           ("firmware", fw_err, tmp_path / "fw.asc")):
        match = SUMMARY.search(err)
        assert match is not None, err
        assert match[1] == role
        steps, sent, received, bad = (int(match[i]) for i in (2, 3, 4, 5))
        assert steps == 30
        assert bad == 0
        assert match[6] == "NONE"
        assert match[7] in {"completed", "stopped by STOP"}
        frames = list(can.LogReader(str(log)))
        # the node's recording holds exactly what it sent and received
        assert len(frames) == sent + received == int(match[8])
        meas = [m.timestamp for m in frames
                if m.arbitration_id == codec.frame_ids["Measurement"]]
        assert len(meas) == steps
        assert meas[-1] == pytest.approx((steps - 1) * period, abs=1.01e-6)  # simulated time
