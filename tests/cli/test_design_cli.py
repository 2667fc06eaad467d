"""hil check (feasibility), hil simulate --explain and the infeasibility warning."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from tomltext import set_keys

from tests.shipped import config_text

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "bench_configs"
PAPER = CONFIGS / "paper_mpc_position_designed.toml"
HIL = [sys.executable, "-m", "hil.cli.main"]


def _hil(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*HIL, *args], capture_output=True, text=True, timeout=600,
                          check=False, cwd=ROOT)


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    text = config_text(PAPER)
    assert old in text
    path = tmp_path / "variant.toml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return path


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("*.toml")), ids=lambda p: p.stem)
def test_check_accepts_every_shipped_config(path: Path) -> None:
    proc = _hil("check", str(path))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "feasible: the cycle fits" in proc.stdout


@pytest.mark.parametrize(("old", "new", "needle"), [
    ("i_max = 40.0", "i_max = 26.0", "the cycle needs 38.1 A"),  # J alpha / k_t = 37.8 A + B w
    ("u_dc = 48.0", "u_dc = 24.0", "above U_dc/sqrt(3) = 13.9 V"),  # ~19 V needed at 200 rad/s
])
def test_check_refuses_an_infeasible_cycle_with_the_numbers(tmp_path: Path, old: str, new: str,
                                                            needle: str) -> None:
    path = _variant(tmp_path, old, new)
    proc = _hil("check", str(path))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert needle in proc.stdout
    assert "INFEASIBLE" in proc.stdout
    assert "error: infeasible cycle" in proc.stderr
    # simulate runs it anyway (the whole cycle), with a warning
    sim = _hil("simulate", str(path), "--out", str(tmp_path / "s"), "--no-progress")
    assert sim.returncode == 0, sim.stderr
    assert "infeasible cycle" in sim.stderr
    assert needle in sim.stderr


def test_simulate_explain_prints_the_design(tmp_path: Path) -> None:
    foc = _hil("simulate", str(CONFIGS / "paper_foc.toml"), "--out", str(tmp_path / "f"),
               "--duration", "0.005", "--no-progress", "--explain")
    assert foc.returncode == 0, foc.stderr
    assert "current PI K_p 1.65 V/A, K_i 600 V/(A*s)" in foc.stdout
    assert "speed PI K_p 7 A*s/rad, K_i 1458 A/rad" in foc.stdout
    assert "position P K_p 104.2 1/s" in foc.stdout
    mpc = _hil("simulate", str(PAPER), "--out", str(tmp_path / "m"), "--duration", "0.005",
               "--no-progress", "--explain")
    assert mpc.returncode == 0, mpc.stderr
    assert "linearised position loop: omega_n 350.0 rad/s, zeta 1.000" in mpc.stdout
    assert "EKF (designed for load_settling_s = 1.5 ms" in mpc.stdout
    assert "j_uncertainty 0.25: load variance + (j_uncertainty J d_alpha)^2" in mpc.stdout
    exact = tmp_path / "exact.toml"  # a user who knows J: the option reaches the firmware
    exact.write_text(set_keys(config_text(PAPER), "controller.ekf", {"j_uncertainty": "0.0"}),
                     encoding="utf-8")
    plain = _hil("simulate", str(exact), "--out", str(tmp_path / "e"), "--duration", "0.005",
                 "--no-progress", "--explain")
    assert plain.returncode == 0, plain.stderr
    assert "j_uncertainty 0: load variance" in plain.stdout
    # the two-mode load observer: designed for 8 ms, another time or off (0) from the file
    assert "two-mode load observer" in mpc.stdout
    assert "(settling 8 ms)" in mpc.stdout
    assert "two-mode load observer" not in foc.stdout
    for value, needle in (("0.02", "(settling 20 ms)"), ("0.0", None)):
        quiet = tmp_path / f"quiet{value}.toml"
        quiet.write_text(set_keys(config_text(PAPER), "controller.ekf",
                                  {"load_quiet_settling_s": value}), encoding="utf-8")
        run = _hil("simulate", str(quiet), "--out", str(tmp_path / f"q{value}"), "--duration",
                   "0.005", "--no-progress", "--explain")
        assert run.returncode == 0, run.stderr
        if needle is None:
            assert "two-mode load observer" not in run.stdout
        else:
            assert needle in run.stdout
    # off, the trace's t_load_hat is the EKF's own; the vectors are the same either way
    on, off = (np.load(tmp_path / d / "trace.npz") for d in ("m", "q0.0"))
    assert np.array_equal(on["vector"], off["vector"])
    assert not np.array_equal(on["t_load_hat"], off["t_load_hat"])
    assert "cycle needs |i_q| up to 37.8 A" in mpc.stdout  # J alpha / k_t at the ramp start
