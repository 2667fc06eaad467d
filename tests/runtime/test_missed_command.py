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

from hil.store.records import NodeTables

if TYPE_CHECKING:
    from pathlib import Path

HIL = [sys.executable, "-m", "hil.cli.main"]
DROP_EVERY = 10


@pytest.mark.timeout(300)
@pytest.mark.parametrize("policy", ["hold", "zero"])
def test_tick_without_a_fresh_command_applies_the_policy(
        policy: str, short_config, tmp_path: Path) -> None:
    path = short_config("paper_mpc_realtime", duration=0.005, load_at=0.0025)
    text = set_keys(path.read_text(encoding="utf-8"), "timing", {
        "time_scale": "200.0", "watchdog_ticks": "100000", "max_deadline_miss_ratio": "1.0",
        "max_tracking_ratio": "1000.0", "max_latency_p99_period_ratio": "1000.0"})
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
        # [safety] hold_max_ticks = 1 (the default): the first tick of a run of misses holds
        # the vector before it, a second one in a row (a late command on a loaded machine)
        # applies zero voltage
        first = missed[~np.isin(missed - 1, missed)]
        later = missed[np.isin(missed - 1, missed)]
        assert first.size >= (vector.size - 1) // DROP_EVERY // 2
        assert np.all(vector[first] == vector[first - 1])
        assert np.all(vector[later] == 0)
        # and an active vector is really held where one was applied before the miss
        assert np.any(np.isin(first - 1, active))


def test_hold_keeps_a_command_for_hold_max_ticks_then_applies_zero_voltage() -> None:
    """The policy shared by the lockstep plant and the offline twin (the real-time plant
    applies the same rule): fresh at step 0, then none for five steps."""
    from firmware_model.signals import GateCommand
    from hil.plant.params import MissedCommand
    from hil.runtime.link_twin import MissedPolicy

    idle, active = GateCommand(0, 0), GateCommand(0, 3)
    for hold_max, expected in ((1, [3, 3, 0, 0, 0, 0]), (3, [3, 3, 3, 3, 0, 0])):
        policy = MissedPolicy(idle, MissedCommand.HOLD, watchdog_ticks=100, safe_hold=0,
                              steps=6, hold_max=hold_max)
        policy.offer(0, active)
        applied = [policy.command(k)[0].vector for k in range(6)]
        assert applied == expected, hold_max
