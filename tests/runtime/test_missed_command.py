"""``[safety] missed_command``: what a real-time tick without a fresh command applies.

The firmware drops every 10th command on purpose (a scheduled ``drop`` fault on the
command stream), so
the tick after each dropped one has no fresh command; on a loaded machine a late command
adds more such ticks. The plant lists them all (``PlantTiming.missed_ticks``); at each one
the trace must show the policy.
"""

from __future__ import annotations

import subprocess
import sys
from typing import TYPE_CHECKING

import numpy as np
import pytest
from tomltext import set_keys

from hil.runtime.records import NodeTables

if TYPE_CHECKING:
    from pathlib import Path

HIL = [sys.executable, "-m", "hil.cli.main"]
DROP_EVERY = 10


@pytest.mark.timeout(300)
@pytest.mark.parametrize("policy", ["hold", "zero"])
def test_tick_without_a_fresh_command_applies_the_policy(
        policy: str, short_config, tmp_path: Path) -> None:
    path = short_config("paper_mpc_realtime", duration=0.005, load_at=0.0025)
    text = path.read_text(encoding="utf-8")
    for key, value in {"time_scale": "200.0", "watchdog_ticks": "100000",
                       "max_deadline_miss_ratio": "1.0", "max_tracking_ratio": "1000.0",
                       "max_latency_p99_period_ratio": "1000.0"}.items():
        lines = [ln for ln in text.splitlines() if ln.startswith(f"{key} =")]
        if lines:
            text = text.replace(lines[0], f"{key} = {value}")
        else:
            text = text.replace("[timing]\n", f"[timing]\n{key} = {value}\n")
    text = set_keys(text, "safety", {"missed_command": f'"{policy}"'})
    text += (f'\n[[scenario.faults]]\nkind = "drop"\nstart_s = 0.0\nevery = {DROP_EVERY}\n'
             'target = "command"\n')
    path.write_text(text, encoding="utf-8")
    out = tmp_path / "out"
    proc = subprocess.run([*HIL, "bench", str(path), "--out", str(out), "--no-progress"],
                          capture_output=True, text=True, timeout=280, check=False)
    assert proc.returncode in (0, 1), proc.stderr
    with np.load(out / "trace.npz") as trace:
        vector = trace["vector"]
    assert vector.size == 200
    # the ticks the plant found without a fresh command: at least the 19 injected ones
    # (the command answering measurement k = 9, 19, ... is never sent), though with late
    # commands on a loaded machine not necessarily at those ticks
    missed = np.asarray(NodeTables.open(out / "nodes").plant_timing.missed_ticks)
    assert missed.size >= (vector.size - 1) // DROP_EVERY
    active = np.flatnonzero((vector != 0) & (vector != 7))
    assert active.size > 20  # the ramp: MPC applies active vectors most of the time
    if policy == "zero":
        assert np.all(vector[missed] == 0)
    else:
        assert np.all(vector[missed] == vector[missed - 1])
        # and an active vector is really held where one was applied before the miss
        assert np.any(np.isin(missed - 1, active))
