"""The firmware keeps time by the measurement counter: lost measurements never slip it.

Before the counter time base, 1 measurement in 25 lost made the firmware's references
run one period behind the plant per lost frame: over the first 0.1 s of the shipped
real-time config the position error RMS went from 9.7e-4 rad to 0.43 rad (440x). Now a
gap of n advances the firmware n periods, the lost one bridged open loop with the vector
the power stage held.

The loss is the plant's ``[[scenario.faults]]`` drop (``every``) (the plant does not send
measurement k when ``k % N == N - 1``): :func:`_with_drop` is the one place that writes
it (a fault schedule replaces it with ``--fault drop@0:every=N,target=measurement``).

Durations: the physics of the claim is the ramp (5 ms on, 4500 rad/s^2), where a slipped
reference costs ``alpha * t * slip``: over 20 ms of it, 1 in 25 lost would slip 32 periods
(0.8 ms, ~0.05 rad at ~65 rad/s) against a ~1e-3 rad tracking error, so a short run shows
the same 2x / 1.2x bounds as the paper cycle (the full cycle is in docs/design/time-base.md, with
the command that measures it).

Offline and lockstep only, and never skipped: the real-time figures (the full paper cycle)
come from ``benchmarks/bench_lost_frames.py --modes realtime``, which refuses to report on a
busy machine (:mod:`hil.timing.quiet`); a wall-clock run on a shared machine measures the
machine's load (each deadline miss holds a vector one more period, the physics of a lost
frame), so no test here asserts on one.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from tomltext import set_keys
from twins import assert_columns_equal

from hil.config import BenchConfig
from hil.report.metrics import compute_metrics
from hil.runtime.offline import simulate
from tests.shipped import config_text

ROOT = Path(__file__).resolve().parents[2]
REALTIME = ROOT / "bench_configs" / "paper_mpc_realtime.toml"
HIL = [sys.executable, "-m", "hil.cli.main"]

RATIO_1_IN_25 = 2.0
"""Issue bound: 1 in 25 lost -> position error RMS within 2x of the run without loss."""
RATIO_1_IN_100 = 1.2
"""Issue bound: 1 in 100 lost -> within 1.2x."""


def _with_drop(tmp_path: Path, every: int, *, duration: float, hold: bool = True) -> Path:
    """The shipped real-time config, ``duration`` s of the paper cycle, 1 in ``every``
    measurements lost (0: none).

    ``hold``: ``[safety] missed_command = "hold"``, docs/design/spec.md §3's real-time rule
    (a command that misses its tick leaves the last one applied), so the ratios measure the
    time base alone; the default ``"zero"`` adds a zero-voltage period per lost frame
    (physics of the power stage, not of the clock: 1.25x over 0.1 s at 1 in 100, see
    docs/design/time-base.md).
    """
    text = config_text(REALTIME)
    assert "duration = 0.35" in text
    text = text.replace("duration = 0.35", f"duration = {duration}")
    text = set_keys(text, "safety", {"missed_command": '"hold"' if hold else '"zero"'})
    if every:
        text += ("\n[[scenario.faults]]\nkind = \"drop\"\nstart_s = 0.0\n"
                 f"every = {every}\ntarget = \"measurement\"\n")
    path = tmp_path / f"realtime_drop{every}{'_hold' if hold else ''}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _offline_rms(path: Path) -> float:
    config = BenchConfig.from_toml(path)
    r = simulate(config)
    m = compute_metrics(config, r.plant, r.samples, r.firmware, r.loop_wall_s)
    assert m["steps"] == config.steps  # one row per control period, lost ones included
    return float(m["position_error_rms_rad"])


@pytest.mark.timeout(600)
def test_offline_twin_keeps_time_through_lost_measurements(tmp_path: Path) -> None:
    duration = 0.05
    base = _offline_rms(_with_drop(tmp_path, 0, duration=duration))
    drop25 = _offline_rms(_with_drop(tmp_path, 25, duration=duration))
    drop100 = _offline_rms(_with_drop(tmp_path, 100, duration=duration))
    assert base < 2e-3  # the loop tracks at all (docs/design/spec.md §1: ~1e-3 rad)
    assert drop25 <= RATIO_1_IN_25 * base, (drop25, base)
    assert drop100 <= RATIO_1_IN_100 * base, (drop100, base)
    # the default power stage (zero voltage when no fresh command came) stays within 2x
    zero25 = _offline_rms(_with_drop(tmp_path, 25, duration=duration, hold=False))
    assert zero25 <= RATIO_1_IN_25 * base, (zero25, base)


@pytest.mark.timeout(600)
def test_lockstep_with_lost_measurements_equals_its_offline_twin(tmp_path: Path) -> None:
    path = _with_drop(tmp_path, 25, duration=0.01, hold=False)  # the default policy
    out = tmp_path / "bench"
    proc = subprocess.run([*HIL, "bench", str(path), "--mode", "lockstep", "--out", str(out),
                           "--no-progress"], capture_output=True, text=True, timeout=300,
                          check=False)
    # exit 0: the 15 lost frames are the schedule's (injected), and the loss threshold
    # applies to unexplained losses only
    assert proc.returncode == 0, proc.stderr
    config = BenchConfig.from_toml(path)
    result = simulate(config)
    from hil.report.outputs import trace_arrays

    twin = trace_arrays(config, result.plant, result.firmware)
    with np.load(out / "trace.npz") as trace:
        assert trace["t"].size == config.steps == 400
        assert_columns_equal(trace, twin)
    timing = json.loads((out / "timing.json").read_text())
    fw = timing["link"]["firmware_rx"]
    # measurements 24, 49, ..., 374 are bridged (399 is the last: nothing follows it)
    assert (fw["gaps"], fw["gap_periods"], fw["lost"]) == (15, 15, 15)
