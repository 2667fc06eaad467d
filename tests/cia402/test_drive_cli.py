"""`hil drive`'s command line: bad input (exit 2), the arming check, --duration (exit 0)."""

from __future__ import annotations

import json
import subprocess
from typing import TYPE_CHECKING

from tests.cia402.master import CONFIG, HIL

if TYPE_CHECKING:
    from pathlib import Path


def _run(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*HIL, "drive", str(CONFIG), *args], capture_output=True, text=True,
                          timeout=timeout, check=False)


def test_bad_input_and_an_unarmed_physical_bus_exit_2(hil_cli, tmp_path: Path) -> None:
    def _drive(*args: str) -> subprocess.CompletedProcess[str]:  # in-process: fast
        return hil_cli("drive", str(CONFIG), *args)

    p = _drive()
    assert p.returncode == 2
    assert "--node-id" in p.stderr
    p = _drive("--node-id", "128")
    assert p.returncode == 2
    assert "1..127" in p.stderr
    p = _drive("--node-id", "5", "-i", "socketcan", "-c", "can0")
    assert p.returncode == 2
    assert "--arm" in p.stderr
    p = _drive("--replay", str(tmp_path))
    assert p.returncode == 2
    assert "canopen_inputs.json" in p.stderr
    (tmp_path / "canopen_inputs.json").write_text(json.dumps(
        {"node_id": 5, "sync_clock": False, "inputs": []}))
    p = _drive("--replay", str(tmp_path))
    assert p.returncode == 2
    assert "--sync-clock" in p.stderr


def test_duration_ends_the_run_with_its_outputs(fresh_hub: str, tmp_path: Path) -> None:
    out = tmp_path / "run"
    p = _run("--node-id", "5", "-i", "remote", "-c", fresh_hub, "--duration", "0.05",
               "--out", str(out))
    assert p.returncode == 0, p.stderr
    report = json.loads((out / "canopen.json").read_text())
    assert report["steps"] >= 2000  # 0.05 s at T_s = 25 µs
    assert report["state"] == "SWITCH_ON_DISABLED"
    assert (out / "plant_rows.f64").stat().st_size > 0
