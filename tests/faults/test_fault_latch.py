"""A scheduled fault the drive reacts to with a latch: ``ended_by = "fault_latch"``, exit 0
when the reaction met its bound, the safe state's physics in the true trace, and the
lockstep run equal to its offline twin."""

from __future__ import annotations

import json
import subprocess
import sys
from typing import TYPE_CHECKING

import numpy as np
import pytest
from tomltext import set_keys
from twins import assert_columns_equal

from hil.faults.report import latch_met_bounds

if TYPE_CHECKING:
    from pathlib import Path

HIL = [sys.executable, "-m", "hil.cli.main"]
T_S = 25e-6
WATCHDOG = 20


@pytest.mark.timeout(400)
def test_silenced_firmware_latches_the_watchdog_within_its_bound(short_path,
                                                                  tmp_path: Path) -> None:
    config = short_path(extra="", duration=0.012)
    text = config.read_text(encoding="utf-8")
    text = set_keys(text, "timing", {"watchdog_ticks": str(WATCHDOG)})
    config.write_text(text, encoding="utf-8")
    fault = "silence@0.004:target=command"
    runs = {}
    for sub in ("simulate", "bench"):
        out = tmp_path / sub
        proc = subprocess.run([*HIL, sub, str(config), "--out", str(out), "--no-progress",
                               "--fault", fault], capture_output=True, text=True, timeout=300,
                              check=False)
        # the latch is the reaction under test: met its bound -> exit 0
        assert proc.returncode == 0, proc.stderr
        assert "fault latch" in proc.stderr
        runs[sub] = out
    metrics = json.loads((runs["simulate"] / "metrics.json").read_text())
    timing = json.loads((runs["bench"] / "timing.json").read_text())
    assert metrics["ended_by"] == "fault_latch"
    assert timing["ended_by"] == "fault_latch"
    item = timing["faults"][0]
    assert item == metrics["faults"][0]
    # no fresh command from 4 ms on: the watchdog latches WATCHDOG periods after the last one
    assert item["injected_at_s"] == pytest.approx(0.004, abs=T_S / 2)
    assert item["time_to_safe_state_s"] == pytest.approx((WATCHDOG - 1) * T_S, abs=T_S / 2)
    assert item["bound_s"] == pytest.approx((WATCHDOG + 1) * T_S)
    assert item["met_bound"] is True
    assert item["detected_by"].startswith("plant watchdog")
    trip = round(item["safe_state_at_s"] / T_S)
    with np.load(runs["simulate"] / "trace.npz") as a, np.load(runs["bench"] / "trace.npz") as b:
        assert_columns_equal(b, a)
        i_q = a["i_q"]
        # the run goes on for [safety] safe_hold_s (5 ms) so the decay shows; under the safe
        # state (active short circuit by default) the current decays towards the
        # short-circuit current, far below the driving current at the trip
        assert len(i_q) == trip + round(0.005 / T_S)
        assert abs(i_q[-1]) < 0.5 * max(abs(i_q[trip - 1]), 1.0)


def test_met_bounds_takes_the_last_fault_before_the_latch() -> None:
    section = [
        {"injected_at_s": 0.001, "safe_state_at_s": 0.01, "met_bound": False},
        {"injected_at_s": 0.009, "safe_state_at_s": 0.01, "met_bound": True},
        {"injected_at_s": None, "safe_state_at_s": None, "met_bound": None},
    ]
    assert latch_met_bounds(section)
    section[1]["met_bound"] = False
    assert not latch_met_bounds(section)
