"""``hil simulate`` as a user runs it: outputs, and Ctrl-C keeps what was computed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from twins import assert_partial_outputs

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "bench_configs" / "paper_mpc_position_designed.toml"


def test_simulate_writes_the_spec_outputs(tmp_path: Path) -> None:
    out = tmp_path / "new" / "dir"
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli.main", "simulate", str(CONFIG), "--out", str(out),
         "--duration", "0.02", "--no-progress"],
        capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["steps"] == 800
    assert metrics["controller"] == "mpc_position"
    with np.load(out / "trace.npz") as trace:
        assert {"t", "theta", "omega", "i_d", "i_q", "t_load", "theta_ref", "omega_ref",
                "i_a_meas", "i_b_meas", "encoder", "vector", "omega_hat", "theta_hat",
                "t_load_hat"} <= set(trace.files)
        assert trace["t"].size == 800


@pytest.mark.timeout(300)
def test_ctrl_c_writes_the_steps_completed(tmp_path: Path) -> None:
    out = tmp_path / "out"
    env = dict(os.environ, HIL_JIT="0")  # plain Python: slow enough to interrupt mid-run
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil.cli.main", "simulate", str(CONFIG), "--out", str(out),
         "--duration", "20", "--no-progress"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        start_new_session=True)
    time.sleep(6.0)
    os.killpg(proc.pid, signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert_partial_outputs(out, fewer_than=800_000)
    assert "interrupted after" in stderr
