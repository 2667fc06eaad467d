"""`hil move` drives a standalone `hil firmware` + `hil plant` pair on the hub, as a PLC."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hil.store.records import (
    FIRMWARE_RECORD,
    FIRMWARE_STATUS,
    RECORD_COLUMNS,
    FileTable,
    column,
    read_status,
)

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "bench_configs" / "paper_foc.toml"
HOLD = ROOT / "bench_configs" / "scenarios" / "hold.toml"
HIL = [sys.executable, "-m", "hil.cli.main"]


def _move(bus: list[str], *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*HIL, "move", *bus, *args], capture_output=True, text=True,
                          timeout=240, check=False)


@pytest.mark.timeout(600)
def test_hil_move_enables_the_drive_and_moves_it_to_a_position(fresh_hub: str,
                                                               tmp_path: Path) -> None:
    bus = ["-i", "remote", "-c", fresh_hub]
    fw = subprocess.Popen([*HIL, "firmware", str(CONFIG), *bus, "--out", str(tmp_path / "fw")],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    plant = subprocess.Popen([*HIL, "plant", str(CONFIG), "--scenario", str(HOLD),
                              "--duration", "60", "--no-sequencer", *bus, "--out",
                              str(tmp_path / "plant")],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        p = _move(bus, "--shutdown", "--switch-on", "--wait-state", "SwitchedOn",
                  "--timeout", "120")
        assert p.returncode == 0, p.stderr
        assert "drive state SWITCHED_ON" in p.stdout
        p = _move(bus, "--enable", "--wait-state", "OperationEnabled", "--timeout", "120")
        assert p.returncode == 0, p.stderr
        assert "drive state OPERATION_ENABLED" in p.stdout
        p = _move(bus, "--position", "1.0", "--omega-max", "40", "--alpha", "2000",
                  "--wait-target", "0.01", "--timeout", "180")
        assert p.returncode == 0, p.stdout + p.stderr
        assert "on target" in p.stdout
        p = _move(bus, "--disable", "--wait-state", "SwitchOnDisabled", "--timeout", "60")
        assert p.returncode == 0, p.stderr
    finally:
        plant.send_signal(signal.SIGINT)  # ends the run: the plant stops the firmware
        for proc in (plant, fw):
            try:
                proc.wait(timeout=300)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    assert plant.returncode == 130, plant.stderr  # interrupted, outputs written
    status = read_status(tmp_path / "fw" / FIRMWARE_STATUS)  # the firmware's last words
    drive = status["drive"]
    assert [t["to"] for t in drive["transitions"]] == [
        "READY_TO_SWITCH_ON", "SWITCHED_ON", "OPERATION_ENABLED", "SWITCH_ON_DISABLED"]
    assert [m["kind"] for m in drive["moves"]] == ["position"]
    assert drive["moves"][0]["theta_target_rad"] == pytest.approx(1.0, abs=1e-4)
    # the executed reference ends on the target; the rotor followed it (firmware's log)
    record = FileTable(tmp_path / "fw" / FIRMWARE_RECORD, len(RECORD_COLUMNS))
    theta_ref = column(record, RECORD_COLUMNS.index("theta_ref"))
    assert np.any(np.abs(theta_ref - 1.0) < 1e-4)
    json.dumps(drive)  # drive.json material


def test_hil_move_refuses_a_physical_bus_without_arm_and_nonsense() -> None:
    p = _move(["-i", "socketcan", "-c", "can0"], "--enable")
    assert p.returncode == 2
    assert "--arm" in p.stderr
    p = _move(["-i", "virtual", "-c", "x"])
    assert p.returncode == 2
    assert "nothing to do" in p.stderr
    p = _move(["-i", "virtual", "-c", "x"], "--velocity", "1", "--wait-target", "0.1")
    assert p.returncode == 2
    assert "--wait-target needs a --position move" in p.stderr
    p = _move(["-i", "virtual", "-c", "x"], "--position", "1", "--omega-max", "5000")
    assert p.returncode == 2
    assert "omega_max" in p.stderr
    p = _move(["-i", "virtual", "-c", "x"], "--enable")  # the drive is another process
    assert p.returncode == 2
    assert "connects buses inside one process only" in p.stderr
