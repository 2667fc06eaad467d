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


def _realtime(path: Path, out: Path) -> tuple[float, dict]:  # type: ignore[type-arg]
    proc = subprocess.run([*HIL, "bench", str(path), "--out", str(out), "--no-progress"],
                          capture_output=True, text=True, timeout=600, check=False)
    # the lost frames are injected by the schedule, not unexplained: they fail no check;
    # exit 1 would be a timing check (deadline misses) on a loaded machine
    assert proc.returncode in (0, 1), proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    timing = json.loads((out / "timing.json").read_text())
    return float(metrics["position_error_rms_rad"]), timing


OVERLOAD_MISS_RATIO = 0.01
"""Above 1 % deadline misses the wall clock, not the link, decides the tracking (each miss
holds a vector one more period, the physics of a lost frame): the comparison then says
nothing about the time base, and the test says so instead of asserting on load noise."""


@pytest.mark.timeout(900)
def test_realtime_position_error_with_lost_measurements(tmp_path: Path) -> None:
    """Shipped real-time config (time scale 400, 10 ms wall period), seed 1, 20 ms."""
    duration = 0.02
    runs = {every: _realtime(_with_drop(tmp_path, every, duration=duration),
                             tmp_path / f"drop{every}") for every in (0, 25, 100)}
    for every in (25, 100):
        t = runs[every][1]
        # detection: every lost measurement the firmware saw a successor of is a counted,
        # bridged gap (k = every-1, 2 every-1, ... below the last cycle run)
        fw = t["link"]["firmware_rx"]
        assert fw["gaps"] == fw["gap_periods"] == fw["lost"] == (t["cycles"] - 1) // every
    overloaded = [e for e, (_, t) in runs.items()
                  if t["deadline_misses"] > OVERLOAD_MISS_RATIO * t["cycles"]]
    if overloaded:
        pytest.skip(f"machine overloaded: deadline misses above 1 % in the runs with "
                    f"drop every {overloaded} (rerun alone)")
    base = runs[0][0]
    assert runs[25][0] <= RATIO_1_IN_25 * base, (runs[25][0], base)
    assert runs[100][0] <= RATIO_1_IN_100 * base, (runs[100][0], base)
