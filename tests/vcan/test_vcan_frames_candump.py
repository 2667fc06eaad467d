"""``bus.frames`` of a lockstep bench on vcan0 against ``candump -L`` (can-utils), a listener
that shares no code with the bench, started before it: equal counts per DBC frame for
Measurement, GateCommand and the motion frames; heartbeats within +-2 (they are sent on a
wall-clock timer from each node's start to its end, outside the monitor's START..end
window at the edges). The hub twin of this test is
``tests/runtime/test_independent_listener.py``."""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    from collections.abc import Callable

    from .conftest import Candump

pytestmark = pytest.mark.vcan

CONFIG = Path(__file__).resolve().parents[1] / "data" / "vcan_short_mpc.toml"
HIL = [sys.executable, "-m", "hil.cli.main"]
EQUAL = ("Measurement", "GateCommand", "DriveControl", "MoveStart", "MoveVelocity",
         "MovePosition")
HEARTBEATS = ("PlantHeartbeat", "FirmwareHeartbeat")
HEARTBEAT_EDGE = 2


def test_bus_frames_equal_candumps_counts(
    candump: Callable[[str], Candump], hil_dbc: Any, vcan_channel: str, tmp_path: Path,
    timing_slack: float,
) -> None:
    out = tmp_path / "bench"
    with candump("bench") as cap:
        proc = subprocess.run(
            [*HIL, "bench", str(CONFIG), "--mode", "lockstep", "--out", str(out), "-i",
             "socketcan", "-c", vcan_channel, "--no-progress", "--no-plots"],
            capture_output=True, text=True, timeout=120 * timing_slack, check=False)
        assert proc.returncode == 0, proc.stderr
    frames = cap.stop()
    names = {m.frame_id: m.name for m in hil_dbc.messages}
    heard = Counter(names.get(m.arbitration_id, hex(m.arbitration_id)) for m in frames)
    counted = json.loads((out / "metrics.json").read_text())["bus"]["frames"]
    steps = json.loads((out / "metrics.json").read_text())["steps"]
    assert heard["Measurement"] == counted["Measurement"] == steps
    assert heard["GateCommand"] == counted["GateCommand"] == steps
    for name in EQUAL:
        assert heard.get(name, 0) == counted.get(name, 0), (name, heard, counted)
    for name in HEARTBEATS:
        assert counted[name] >= 1, name
        assert abs(heard.get(name, 0) - counted[name]) <= HEARTBEAT_EDGE, (name, heard,
                                                                          counted)
    assert set(heard) <= set(names.values()), heard
