"""A lockstep bench run (two real processes over the embedded hub) equals its offline twin."""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest
from twins import assert_columns_equal, assert_partial_outputs

from hil.config import BenchConfig
from hil.link.codec import Codec
from hil.report.metrics import compute_metrics
from hil.runtime.offline import simulate
from tests.runkey import run_key

PAPER_CONFIGS = ("paper_mpc_position_si", "paper_mpc_position_el", "paper_mpc_position_designed",
                 "paper_mpc_speed_p", "paper_foc")

HIL = [sys.executable, "-m", "hil.cli.main"]
WALL_CLOCK_KEYS = {"firmware_step_median_us", "loop_wall_s"}


def _hil(*args: str, timeout: float = 240.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*HIL, *args], capture_output=True, text=True, timeout=timeout,
                          check=False)


@pytest.mark.timeout(600)
@pytest.mark.parametrize("name", PAPER_CONFIGS)
def test_lockstep_bench_reproduces_offline_twin(name: str, short_config, tmp_path: Path) -> None:
    path = short_config(name)
    out = tmp_path / "bench"
    log = tmp_path / "bus.asc"
    t0 = time.perf_counter()
    proc = _hil("bench", str(path), "--out", str(out), "--no-progress", "--log", str(log),
                *(() if name == "paper_mpc_position_designed" else ("--no-plots",)))
    total = time.perf_counter() - t0
    assert proc.returncode == 0, proc.stderr
    bench = json.loads((out / "metrics.json").read_text())
    # loop_wall_s is the loop alone (docs/design/spec.md §5): the command's start-up (three
    # interpreters,
    # imports, kernel loading, the heartbeat wait) and log writing take well over 0.5 s
    assert 0.0 < bench["loop_wall_s"] < total - 0.5
    # the readable summary and, by default, the paper-style figures
    assert "position error RMS" in proc.stdout
    assert "timing checks: PASS" in proc.stdout
    # each process reports its peak resident set (benchmarks/bench_memory.py compares a run's
    # with a 10x longer one's): an interpreter with numpy and the kernels loaded is > 20 MiB
    peaks = json.loads((out / "timing.json").read_text())["peak_rss_mib"]
    assert set(peaks) == {"bench", "plant", "firmware"}
    assert all(isinstance(v, float) and v > 20.0 for v in peaks.values()), peaks
    figures = sorted(p.name for p in out.glob("fig*.png"))
    if name == "paper_mpc_position_designed":
        assert {"fig4_iq.png", "fig7_position_error.png"} <= set(figures)
    else:
        assert figures == []  # --no-plots

    config = BenchConfig.from_toml(path)
    result = simulate(config)
    offline = compute_metrics(config, result.plant, result.samples, result.firmware,
                              result.loop_wall_s)
    assert bench["steps"] == offline["steps"] == config.steps
    for key, value in offline.items():
        if key not in WALL_CLOCK_KEYS:
            assert bench[key] == value, key

    from hil.report.outputs import trace_arrays

    twin = trace_arrays(config, result.plant, result.firmware)
    with np.load(out / "trace.npz") as trace:
        assert sorted(trace.files) == sorted(twin)
        assert_columns_equal(trace, twin)

    # the bus carried one measurement and one command per step, counters consecutive
    frames = bench["bus"]["frames"]
    command = "PwmCommand" if name == "paper_foc" else "GateCommand"
    assert frames["Measurement"] >= config.steps
    assert frames[command] >= config.steps
    codec = Codec(e2e_key=run_key(out))  # the run's key, from its manifest.json
    meas_id = codec.frame_ids["Measurement"]
    counters = [codec.decode(m.arbitration_id, bytes(m.data), m.timestamp).counter
                for m in can.LogReader(str(log)) if m.arbitration_id == meas_id]
    assert len(counters) == config.steps
    assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(counters))


def test_unarmed_physical_bus_is_refused_with_exit_code_2(tmp_path: Path) -> None:
    config = "bench_configs/paper_mpc_position_designed.toml"
    root = Path(__file__).resolve().parents[2]
    for sub in ("firmware", "plant", "bench"):
        proc = subprocess.run(
            [*HIL, sub, config, "--out", str(tmp_path / sub), "-i", "socketcan", "-c", "can0"],
            capture_output=True, text=True, timeout=120, check=False, cwd=root)
        assert proc.returncode == 2, (sub, proc.stderr)
        assert "--arm" in proc.stderr
        assert "Traceback" not in proc.stderr


@pytest.mark.timeout(300)
def test_ctrl_c_stops_the_bench_cleanly_with_outputs(short_config, tmp_path: Path) -> None:
    path = short_config("paper_mpc_position_designed", duration=2.0, load_at=0.5)
    out = tmp_path / "bench"
    proc = subprocess.Popen([*HIL, "bench", str(path), "--out", str(out), "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    # wait until the bench says its nodes run, then let them run a little
    assert proc.stderr is not None
    started = False
    for line in proc.stderr:
        if "nodes running" in line:
            started = True
            break
    assert started
    time.sleep(2.0)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole process group
    _stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert_partial_outputs(out, fewer_than=80000)
    assert "interrupted" in stderr
