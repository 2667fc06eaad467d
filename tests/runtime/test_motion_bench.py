"""Moves and drive commands over the bus: the firmware executes what the sequencer sends,
at the same steps as offline (lockstep equal to offline, bit for bit), and in real time."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from twins import assert_columns_equal

from hil.config import BenchConfig
from hil.plant.params import LatchCause

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "tests" / "data" / "position_short.toml"
HIL = [sys.executable, "-m", "hil.cli.main"]
WALL_CLOCK_KEYS = {"firmware_step_median_us", "loop_wall_s", "bus"}


def _hil(*args: str, timeout: float = 400.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*HIL, *args], capture_output=True, text=True, timeout=timeout,
                          check=False)


def _load(out: Path) -> tuple[dict[str, np.ndarray], dict[str, object], dict[str, object]]:
    with np.load(out / "trace.npz") as data:
        trace = {k: data[k] for k in data.files}
    metrics = json.loads((out / "metrics.json").read_text())
    drive = json.loads((out / "drive.json").read_text())
    return trace, metrics, drive


@pytest.mark.timeout(900)
@pytest.mark.parametrize("name", ["paper_mpc_position_designed", "paper_foc"])
def test_position_move_and_state_commands_lockstep_equal_offline(name: str,
                                                                 tmp_path: Path) -> None:
    config = str(ROOT / "bench_configs" / f"{name}.toml")
    off, bus = tmp_path / "offline", tmp_path / "lockstep"
    p = _hil("simulate", config, "--scenario", str(SCENARIO), "--out", str(off),
             "--no-progress")
    assert p.returncode == 0, p.stderr
    p = _hil("bench", config, "--scenario", str(SCENARIO), "--out", str(bus),
             "--no-progress", "--mode", "lockstep")
    assert p.returncode == 0, p.stderr
    t_off, m_off, d_off = _load(off)
    t_bus, m_bus, d_bus = _load(bus)
    assert set(t_off) == set(t_bus)
    assert_columns_equal(t_bus, t_off)
    for key, value in m_off.items():
        if key not in WALL_CLOCK_KEYS:
            assert m_bus[key] == value, key
    assert d_bus["transitions"] == d_off["transitions"]
    assert d_bus["moves"] == d_off["moves"]
    period = 25e-6 if name != "paper_foc" else 1e-4
    assert [(t["t_s"], t["to"]) for t in d_bus["transitions"]] == [
        (0.0, "READY_TO_SWITCH_ON"), (0.0, "OPERATION_ENABLED"),
        (pytest.approx(0.023), "SWITCH_ON_DISABLED"),
        (pytest.approx(0.024), "READY_TO_SWITCH_ON"), (pytest.approx(0.024), "OPERATION_ENABLED")]
    assert d_bus["moves"][0]["start_step"] == round(0.002 / period)
    # while disabled the firmware sends enable = 0: the plant applies its safe state (latch
    # cause DISABLE) from the first disabled command it applies to the last; the bench's
    # enable at 24 ms releases it with the first enabled command (actuation delay d)
    d = BenchConfig.from_toml(config).timing.actuation_delay_steps
    off_at, on_at = round(0.023 / period), round(0.024 / period)
    assert np.array_equal(np.flatnonzero(t_bus["latch"]), np.arange(off_at + d, on_at + d))
    assert set(t_bus["latch"][off_at + d:on_at + d].tolist()) == {int(LatchCause.DISABLE)}
    assert d_bus["late_moves"] == 0
    frames = m_bus["bus"]["frames"]  # type: ignore[index]
    assert (frames["DriveControl"], frames["MoveStart"], frames["MovePosition"]) == (3, 1, 1)
    # the move arrived: the rotor is on target (one encoder count = 9.6e-5 rad) before the
    # disable, within the tracking error of the controller (a few mrad during the move)
    i = int(0.0225 / period)
    assert abs(t_bus["theta"][i] - 0.3) < 2e-3
    assert abs(t_bus["theta_ref"][i] - 0.3) < 1e-4


@pytest.mark.timeout(900)
def test_position_move_in_real_time(tmp_path: Path) -> None:
    config = str(ROOT / "bench_configs" / "paper_mpc_realtime.toml")
    out = tmp_path / "rt"
    p = _hil("bench", config, "--scenario", str(SCENARIO), "--out", str(out), "--no-progress",
             "--mode", "realtime", "--duration", "0.0225")
    assert p.returncode in (0, 1), p.stderr  # 1: a timing threshold missed under load
    trace, metrics, drive = _load(out)
    timing = json.loads((out / "timing.json").read_text())
    assert timing["mode"] == "realtime"
    assert drive["moves"][0]["start_step"] == 80
    assert drive["late_moves"] == 0  # sent 20 steps ahead: in time even on the wall clock
    # on target at the end of the move; tolerance: the real-time tracking error is within
    # 2x offline's (paper_mpc_realtime's own check), offline ~1 mrad during this move
    assert abs(trace["theta"][-1] - 0.3) < 5e-3
    assert metrics["position_error_max_rad"] < 1e-2
