"""The issue's figure: the paper cycle (seed 1, full MPC) with every 25th measurement lost
(`--fault drop@0:every=25,target=measurement`): position error RMS within 2x of the
loss-free run, and the lockstep bench with the same fault equal to `hil simulate` bit for
bit (trace and metrics), every loss accounted as injected."""

from __future__ import annotations

import json
import subprocess
import sys
from typing import TYPE_CHECKING

import numpy as np
import pytest
from twins import assert_columns_equal

from .conftest import CONFIG_DIR

if TYPE_CHECKING:
    from pathlib import Path

HIL = [sys.executable, "-m", "hil.cli.main"]
FAULT = "drop@0:every=25,target=measurement"
WALL_KEYS = {"loop_wall_s", "firmware_step_median_us", "bus"}


@pytest.mark.timeout(900)
def test_paper_cycle_with_one_measurement_in_25_lost(tmp_path: Path) -> None:
    config = str(CONFIG_DIR / "paper_mpc_position_designed.toml")
    runs = {
        "clean": ["simulate", config],
        "drop": ["simulate", config, "--fault", FAULT],
        "bench": ["bench", config, "--mode", "lockstep", "--fault", FAULT, "--no-plots"],
    }
    for name, args in runs.items():
        proc = subprocess.run([*HIL, *args, "--seed", "1", "--out", str(tmp_path / name),
                               "--no-progress"], capture_output=True, text=True, timeout=800,
                              check=False)
        assert proc.returncode == 0, (name, proc.stderr)
    metrics = {name: json.loads((tmp_path / name / "metrics.json").read_text())
               for name in runs}
    clean = metrics["clean"]["position_error_rms_rad"]
    drop = metrics["drop"]["position_error_rms_rad"]
    assert drop > clean  # the losses cost something (measured 1.28x) ...
    assert drop <= 2.0 * clean  # ... within the 2x
    bench = metrics["bench"]
    for key, value in metrics["drop"].items():
        if key not in WALL_KEYS:
            assert bench[key] == value, key
    with (np.load(tmp_path / "drop" / "trace.npz") as a,
          np.load(tmp_path / "bench" / "trace.npz") as b):
        assert sorted(a.files) == sorted(b.files)
        assert_columns_equal(b, a)
        steps = len(a["t"])
    timing = json.loads((tmp_path / "bench" / "timing.json").read_text())
    # measurement k is dropped for k = 24, 49, ...: every loss injected, none unexplained
    assert timing["injected"]["lost"] == timing["frames_lost"] == (steps - 1) // 25
    assert timing["unexplained"] == dict.fromkeys(
        ("lost", "duplicate", "out_of_order", "corrupt"), 0)
