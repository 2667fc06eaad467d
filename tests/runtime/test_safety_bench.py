"""The plant's protection over the bus: a trip in a lockstep run equals its offline twin,
shows in the trace and in the plant's heartbeat, and the safe state's physics acts."""

from __future__ import annotations

import json
import subprocess
import sys
from typing import TYPE_CHECKING

import can
import numpy as np
import pytest
from tomltext import set_keys
from twins import assert_columns_equal, offline_trace

from hil.config import BenchConfig
from hil.link.codec import PLANT_HEARTBEAT, Codec
from hil.link.frames import Fault, Heartbeat, NodeState
from hil.plant.params import LatchCause
from tests.runkey import run_key

if TYPE_CHECKING:
    from pathlib import Path

HIL = [sys.executable, "-m", "hil.cli.main"]


def _with_safety(path: Path, **keys: str) -> Path:
    text = path.read_text(encoding="utf-8")
    text = set_keys(text, "safety", keys)
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.timeout(600)
@pytest.mark.parametrize("safe_state", ["freewheel", "asc"])
def test_over_current_trip_in_lockstep_equals_offline_and_shows_in_heartbeat(
        safe_state: str, short_config, tmp_path: Path) -> None:
    """i_trip = 20 A < the 37.8 A the ramp needs: the plant trips early in the ramp."""
    path = _with_safety(short_config("paper_mpc_position_designed", duration=0.015,
                                     load_at=0.0075),
                        i_trip="20.0", safe_state=f'"{safe_state}"')
    out = tmp_path / "bench"
    log = tmp_path / "bus.asc"
    proc = subprocess.run([*HIL, "bench", str(path), "--out", str(out), "--no-progress",
                           "--log", str(log)], capture_output=True, text=True, timeout=300,
                          check=False)
    assert proc.returncode == 0, proc.stderr
    config = BenchConfig.from_toml(path)
    twin = offline_trace(config)
    with np.load(out / "trace.npz") as trace:
        assert_columns_equal(trace, twin)
        latch = trace["latch"]
        t = trace["t"]
        i_abs = np.hypot(trace["i_d"], trace["i_q"])
        i_peak = np.max(np.abs([trace["i_a"], trace["i_b"], trace["i_c"]]), axis=0)
    tripped = np.flatnonzero(latch)
    assert tripped.size > 0
    k0 = int(tripped[0])
    assert np.all(latch[k0:] == int(LatchCause.OVER_CURRENT))  # latched to the end
    # the trip (on the peak phase current) latched inside step k0 - 1, which started below
    # i_trip: within one period of the crossing, before any control instant saw 20 A
    assert np.max(i_peak[:k0]) <= 20.0
    assert i_peak[k0 - 1] > 17.0  # the ramp's ~2 A per step was about to cross
    # after it the firmware's vectors no longer act: the current decays
    if safe_state == "freewheel":  # at ~25 rad/s the diodes block once the current is 0
        assert np.all(i_abs[t > t[k0] + 1e-3] == 0.0)
    else:  # short circuit: RL decay (tau = L/R = 2.75 ms) towards the small short-circuit
        # current of the back-EMF (~1 A at 25 rad/s): after 3 tau below 10 % of the peak
        late = t > t[k0] + 3 * 2.75e-3
        assert late.sum() > 40
        assert np.max(i_abs[late]) < 0.1 * np.max(i_abs)
    # the plant's heartbeat says so
    codec = Codec(e2e_key=run_key(out))  # the run's key, from its manifest.json
    hb_id = codec.frame_ids[PLANT_HEARTBEAT]
    beats = [codec.decode(m.arbitration_id, bytes(m.data), m.timestamp).payload
             for m in can.LogReader(str(log)) if m.arbitration_id == hb_id]
    assert all(isinstance(b, Heartbeat) for b in beats)
    assert any(b.state is NodeState.SAFE_STATE and b.faults & Fault.OVER_CURRENT
               for b in beats if isinstance(b, Heartbeat))
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["steps"] == config.steps
