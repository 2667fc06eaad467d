"""``bus.frames`` of a lockstep bench on vcan0 against ``candump -L`` (can-utils), a listener
that shares no code with the bench, started before it: equal counts per DBC frame for
Measurement, GateCommand and the motion frames; heartbeats within +-2 (they are sent on a
wall-clock timer from each node's start to its end, outside the monitor's START..end
window at the edges). The run is the session's ``vcan_lockstep_run`` (tests/vcan/conftest.py;
the `hil shadow` beside it never sends). The hub twin of this test is
``tests/runtime/test_independent_listener.py``."""

from __future__ import annotations

import json
from collections import Counter
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    from .conftest import VcanLockstepRun

pytestmark = pytest.mark.vcan

EQUAL = ("Measurement", "GateCommand", "DriveControl", "MoveStart", "MoveVelocity",
         "MovePosition")
HEARTBEATS = ("PlantHeartbeat", "FirmwareHeartbeat")
HEARTBEAT_EDGE = 2


@pytest.mark.timeout(1800)  # the first one runs the session's bench, shadow, candump
def test_bus_frames_equal_candumps_counts(vcan_lockstep_run: VcanLockstepRun,
                                          hil_dbc: Any) -> None:
    run = vcan_lockstep_run
    assert run.returncode == 0, run.stderr
    names = {m.frame_id: m.name for m in hil_dbc.messages}
    heard = Counter(names.get(m.arbitration_id, hex(m.arbitration_id)) for m in run.frames)
    metrics = json.loads((run.out / "metrics.json").read_text())
    counted = metrics["bus"]["frames"]
    steps = metrics["steps"]
    assert heard["Measurement"] == counted["Measurement"] == steps
    assert heard["GateCommand"] == counted["GateCommand"] == steps
    for name in EQUAL:
        assert heard.get(name, 0) == counted.get(name, 0), (name, heard, counted)
    for name in HEARTBEATS:
        assert counted[name] >= 1, name
        assert abs(heard.get(name, 0) - counted[name]) <= HEARTBEAT_EDGE, (name, heard,
                                                                          counted)
    assert set(heard) <= set(names.values()), heard
