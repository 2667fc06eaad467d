"""`hil move --protocol canopen` drives `hil drive` (both real processes) over the hub."""

from __future__ import annotations

import json
import subprocess

import pytest

from tests.cia402.master import CONFIG, HIL, NODE

pytestmark = pytest.mark.timeout(600)


def _move(bus: list[str], *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*HIL, "move", *bus, "--protocol", "canopen", "--node-id", str(NODE),
                           *args], capture_output=True, text=True, timeout=300, check=False)


@pytest.mark.slow
def test_hil_move_canopen_moves_one_revolution_in_si_units(start_drive, fresh_hub) -> None:
    bus = ["-i", "remote", "-c", fresh_hub]
    drive = start_drive()
    p = _move(bus, "--switch-on", "--wait-state", "SwitchedOn", "--timeout", "120")
    assert p.returncode == 0, p.stdout + p.stderr
    p = _move(bus, "--enable", "--wait-state", "OperationEnabled", "--timeout", "120")
    assert p.returncode == 0, p.stdout + p.stderr
    assert "65536 units/rad" not in p.stdout  # the factor group: 65536 / 2 pi per rad
    assert "10430.4 units/rad" in p.stdout
    p = _move(bus, "--position", "6.283185307", "--omega-max", "30", "--alpha", "1000",
              "--wait-target", "0.0005", "--timeout", "120")
    assert p.returncode == 0, p.stdout + p.stderr
    assert "on target" in p.stdout
    p = _move(bus, "--disable", "--wait-state", "SwitchOnDisabled", "--timeout", "60")
    assert p.returncode == 0, p.stdout + p.stderr
    code, err = drive.stop()
    assert code == 130, err
    report = json.loads((drive.out / "canopen.json").read_text())
    path = [t["to"] for t in report["transitions"]]
    assert path[:4] == ["SWITCH_ON_DISABLED", "READY_TO_SWITCH_ON", "SWITCHED_ON",
                        "OPERATION_ENABLED"]
    assert path[-1] == "SWITCH_ON_DISABLED"
    moves = json.loads((drive.out / "drive.json").read_text())["moves"]
    assert moves[-1]["kind"] == "position"
    assert moves[-1]["theta_target_rad"] == pytest.approx(6.283185307, abs=1e-4)


def test_hil_move_canopen_refuses_a_physical_bus_without_arm_and_bad_node_ids() -> None:
    p = _move(["-i", "socketcan", "-c", "can0"], "--enable")
    assert p.returncode == 2
    assert "--arm" in p.stderr
    p = subprocess.run([*HIL, "move", "--protocol", "canopen", "--node-id", "0", "--enable"],
                       capture_output=True, text=True, timeout=60, check=False)
    assert p.returncode == 2
    assert "1..127" in p.stderr
    p = subprocess.run([*HIL, "move", "--csp", str(CONFIG), "--enable"],
                       capture_output=True, text=True, timeout=60, check=False)
    assert p.returncode == 2
    assert "--protocol canopen" in p.stderr
