"""``[plant] integrator`` and ``metrics.json`` ``plant_intervals`` through the real ``hil``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from tests.shipped import config_text, shortened

if TYPE_CHECKING:
    from tests.hilcli import HilCli

ROOT = Path(__file__).resolve().parents[2]


def _config(tmp_path: Path, name: str, extra: str = "", duration: float = 0.01) -> Path:
    path = tmp_path / f"{name}.toml"
    text = shortened(config_text(ROOT / "bench_configs" / f"{name}.toml"), duration=duration,
                     load_at=duration / 2)
    path.write_text(text + extra, encoding="utf-8")
    return path


def _metrics(out: Path) -> dict[str, object]:
    data: dict[str, object] = json.loads((out / "metrics.json").read_text())
    return data


@pytest.mark.timeout(300)
def test_plant_intervals_are_equal_in_simulate_and_bench(tmp_path: Path,
                                                         hil_cli: HilCli) -> None:
    """FOC: one interval per PWM segment (up to 7 a period), all by the interval solution."""
    path = _config(tmp_path, "paper_foc")
    sim = hil_cli("simulate", str(path), "--out", str(tmp_path / "sim"), "--no-progress")
    assert sim.returncode == 0, sim.stderr
    proc = subprocess.run([sys.executable, "-m", "hil.cli.main", "bench", str(path), "--out",
                           str(tmp_path / "bench"), "--no-progress", "--no-plots"],
                          capture_output=True, text=True, timeout=240, check=False)
    assert proc.returncode == 0, proc.stderr
    simulated = _metrics(tmp_path / "sim")
    benched = _metrics(tmp_path / "bench")
    intervals = simulated["plant_intervals"]
    assert benched["plant_intervals"] == intervals
    steps = simulated["steps"]
    assert isinstance(intervals, dict)
    assert isinstance(steps, int)
    assert intervals["integrator"] == 0
    assert 3 * steps <= intervals["closed_form"] <= 7 * steps


def test_rk4_is_selectable_and_counted(tmp_path: Path, hil_cli: HilCli) -> None:
    path = _config(tmp_path, "paper_mpc_position_designed", '\n[plant]\nintegrator = "rk4"\n')
    proc = hil_cli("simulate", str(path), "--out", str(tmp_path / "out"), "--no-progress")
    assert proc.returncode == 0, proc.stderr
    metrics = _metrics(tmp_path / "out")
    assert metrics["plant_intervals"] == {"closed_form": 0, "integrator": metrics["steps"]}


def test_dc_link_model_takes_the_integrator(tmp_path: Path, hil_cli: HilCli) -> None:
    """The link's voltage is a state that moves: RK4 for every interval."""
    extra = "\n[dc_link]\ncapacitance = 2e-4\nr_source = 0.05\n"
    path = _config(tmp_path, "paper_mpc_position_designed", extra)
    proc = hil_cli("simulate", str(path), "--out", str(tmp_path / "out"), "--no-progress")
    assert proc.returncode == 0, proc.stderr
    metrics = _metrics(tmp_path / "out")
    assert metrics["plant_intervals"] == {"closed_form": 0, "integrator": metrics["steps"]}


@pytest.mark.parametrize(("value", "says"), [('"euler"', "one of closed_form, rk4"),
                                             ("4", "expected a string"),
                                             ('""', "one of closed_form, rk4")])
def test_bad_integrator_exits_2_naming_the_key(tmp_path: Path, hil_cli: HilCli, value: str,
                                               says: str) -> None:
    extra = f"\n[plant]\nintegrator = {value}\n"
    path = _config(tmp_path, "paper_mpc_position_designed", extra)
    proc = hil_cli("simulate", str(path), "--out", str(tmp_path / "out"), "--no-progress")
    assert proc.returncode == 2
    assert "plant.integrator" in proc.stderr
    assert says in proc.stderr


def test_unknown_plant_key_exits_2(tmp_path: Path, hil_cli: HilCli) -> None:
    path = _config(tmp_path, "paper_mpc_position_designed", "\n[plant]\nh_max = 1e-6\n")
    proc = hil_cli("simulate", str(path), "--out", str(tmp_path / "out"), "--no-progress")
    assert proc.returncode == 2
    assert "plant.h_max" in proc.stderr
