"""``hil sweep``: a Cartesian grid over config keys, run in a process pool, tabulated."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from hil.cli.sweep import apply_key, grid_points, parse_assignment, parse_value
from hil.config import BenchConfig, inline_scenario
from hil.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "bench_configs" / "paper_mpc_position_designed.toml"
HIL = [sys.executable, "-m", "hil.cli.main"]
WALL_CLOCK_KEYS = {"firmware_step_median_us", "loop_wall_s"}


def _hil(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*HIL, *args], capture_output=True, text=True, timeout=600,
                          check=False, cwd=ROOT)


def test_values_are_read_as_toml_and_bare_words_as_strings() -> None:
    assert parse_value("1e4") == 1e4
    assert parse_value("3") == 3
    assert parse_value("true") is True
    assert parse_value('"custom"') == "custom"
    assert parse_value("custom") == "custom"
    assert parse_assignment("a.b=1,2.5,x", multi=True) == ("a.b", [1, 2.5, "x"])
    with pytest.raises(ConfigError, match="KEY=V1"):
        parse_assignment("a.b", multi=True)
    with pytest.raises(ConfigError, match="empty value"):
        parse_assignment("a.b=1,,2", multi=True)


def test_grid_is_the_cartesian_product_last_axis_fastest() -> None:
    points = grid_points([("a", [1, 2]), ("b", ["x", "y", "z"])])
    assert len(points) == 6
    assert points[0] == {"a": 1, "b": "x"}
    assert points[1] == {"a": 1, "b": "y"}
    assert points[-1] == {"a": 2, "b": "z"}


def test_keys_go_into_existing_tables_and_array_elements() -> None:
    # the shipped config names its scenario file: scenario.* keys address that file's table
    data = inline_scenario(tomllib.loads(CONFIG.read_text(encoding="utf-8")), CONFIG, "cfg")
    apply_key(data, "controller.mpc.zeta", 0.7, "cfg")
    apply_key(data, "scenario.moves.1.alpha", 3000.0, "cfg")
    assert data["controller"]["mpc"]["zeta"] == 0.7
    assert data["scenario"]["moves"][1]["alpha"] == 3000.0
    apply_key(data, "controller.ekf.q_t_load", 1e-3, "cfg")  # [controller.ekf] is absent
    assert data["controller"]["ekf"] == {"q_t_load": 1e-3}
    with pytest.raises(ConfigError, match=r"no table \[controller.mpc.zeta\]"):
        apply_key(data, "controller.mpc.zeta.x", 1.0, "cfg")
    with pytest.raises(ConfigError, match="array"):
        apply_key(data, "scenario.moves.5.alpha", 1.0, "cfg")
    with pytest.raises(ConfigError, match="is a table"):
        apply_key(data, "controller.mpc", 1.0, "cfg")


@pytest.mark.timeout(900)
def test_sweep_runs_every_point_and_tabulates_its_metrics(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    proc = _hil("sweep", str(CONFIG), "--out", str(out), "--duration", "0.012",
                "--grid", "controller.mpc.omega_n=200,350", "--grid", "scenario.seed=1,2",
                "--workers", "2", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    assert "4 points" in proc.stdout
    table = json.loads((out / "sweep.json").read_text())
    assert table["grid"] == {"controller.mpc.omega_n": [200, 350], "scenario.seed": [1, 2]}
    assert table["workers"] == 2
    assert table["points_done"] == 4
    assert table["wall_s"] > 0
    points = sorted(table["points"], key=lambda p: p["index"])
    assert [p["params"] for p in points] == grid_points(
        [("controller.mpc.omega_n", [200, 350]), ("scenario.seed", [1, 2])])
    with (out / "sweep.csv").open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4
    assert {r["controller.mpc.omega_n"] for r in rows} == {"200", "350"}
    assert all(r["error"] == "" and int(r["steps"]) == 480 for r in rows)
    # every point is exactly the offline simulation of its config
    from hil.report.metrics import compute_metrics
    from hil.runtime.offline import simulate

    data = inline_scenario(tomllib.loads(CONFIG.read_text(encoding="utf-8")), CONFIG, "cfg")
    data["controller"]["mpc"]["omega_n"] = 350
    data["scenario"]["seed"] = 2
    config = BenchConfig.from_dict(data, source=str(CONFIG), path=CONFIG).with_duration(0.012)
    result = simulate(config)
    want = compute_metrics(config, result.plant, result.samples, result.firmware,
                           result.loop_wall_s)
    got = next(p for p in points if p["params"] == {"controller.mpc.omega_n": 350,
                                                    "scenario.seed": 2})["metrics"]
    for key, value in json.loads(json.dumps(want)).items():
        if key not in WALL_CLOCK_KEYS:
            assert got[key] == value, key
    # the grid really changed something
    rms = {(p["params"]["controller.mpc.omega_n"], p["params"]["scenario.seed"]):
           p["metrics"]["position_error_rms_rad"] for p in points}
    assert len(set(rms.values())) == 4


def test_unknown_key_is_a_clear_error_with_exit_code_2(tmp_path: Path) -> None:
    proc = _hil("sweep", str(CONFIG), "--out", str(tmp_path / "s"),
                "--grid", "controller.mpc.w2=1e-3,2e-3")
    assert proc.returncode == 2
    assert "unknown key(s): controller.mpc.w2" in proc.stderr
    assert "Traceback" not in proc.stderr
    proc = _hil("sweep", str(CONFIG), "--out", str(tmp_path / "s"),
                "--grid", "controler.mpc.zeta=1")
    assert proc.returncode == 2
    assert "unknown top-level key(s)/section(s): controler" in proc.stderr
    proc = _hil("sweep", str(CONFIG), "--out", str(tmp_path / "s"))
    assert proc.returncode == 2
    assert "--grid" in proc.stderr
    assert not (tmp_path / "s" / "sweep.csv").exists()


@pytest.mark.timeout(600)
def test_sweep_over_a_key_whose_table_the_file_leaves_out(tmp_path: Path) -> None:
    assert "[controller.ekf]" not in CONFIG.read_text(encoding="utf-8")
    out = tmp_path / "ekf"
    proc = _hil("sweep", str(CONFIG), "--out", str(out), "--duration", "0.01", "--workers", "1",
                "--no-progress", "--grid", "controller.ekf.load_settling_s=1e-3,4e-3")
    assert proc.returncode == 0, proc.stderr
    points = sorted(json.loads((out / "sweep.json").read_text())["points"],
                    key=lambda p: p["index"])
    assert [p["params"]["controller.ekf.load_settling_s"] for p in points] == [1e-3, 4e-3]
    # different observers, different runs
    rms = [p["metrics"]["position_error_rms_rad"] for p in points]
    assert rms[0] != rms[1]
