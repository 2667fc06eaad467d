"""``bus.frames`` in ``metrics.json`` against a listener that shares no code with the bench:
python-can's own ``can.logger`` started as its own process on the hub before the bench,
its frames named by cantools from the DBC.

The bench's monitor counts from its BenchControl START to the end of the run; the listener
from before the nodes connect until a sentinel frame the test sends after the bench ended
(the frame tells it that everything before it was relayed). Measurement, GateCommand and
the motion frames are sent inside the run only: equal counts. Heartbeats are sent on a
wall-clock timer from each node's start to its end, so the listener may see one or two
more or fewer at the start and stop edges (+-2).
"""

from __future__ import annotations

import json
import os
import queue
import re
import subprocess
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING

import can
import cantools
import pytest

from tests.shipped import config_text

if TYPE_CHECKING:
    from collections.abc import Iterator

ROOT = Path(__file__).resolve().parents[2]
HIL = [sys.executable, "-m", "hil.cli.main"]
DBC = ROOT / "dbc" / "hil_pmsm.dbc"
SENTINEL_ID = 0x7FF
"""Not a frame of the DBC (node 1 uses 0x20..0x3F)."""
EQUAL = ("Measurement", "GateCommand", "DriveControl", "MoveStart", "MoveVelocity",
         "MovePosition")
HEARTBEATS = ("PlantHeartbeat", "FirmwareHeartbeat")
HEARTBEAT_EDGE = 2
"""A heartbeat before the START or after the end of the run (one per node and edge)."""
PRINTED_ID = re.compile(r"ID:\s+([0-9a-fA-F]+)\s")


class Listener:
    """``python -m can.logger`` on the hub, printing each frame (python-can's Printer);
    a thread reads the frame IDs from its stdout."""

    def __init__(self, channel: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "can.logger", "-i", "remote", "-c", channel],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.lines: queue.Queue[str | None] = queue.Queue()
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line)
        self.lines.put(None)

    def wait_connected(self, timeout: float = 60.0) -> None:
        """Until the logger says it is connected (it subscribes before it prints that)."""
        while True:
            line = self.lines.get(timeout=timeout)
            assert line is not None, "can.logger ended before connecting"
            if line.startswith("Connected to"):
                return

    def ids_until_sentinel(self, timeout: float = 60.0) -> list[int]:
        """Every frame ID it printed up to the sentinel."""
        ids: list[int] = []
        while True:
            line = self.lines.get(timeout=timeout)
            assert line is not None, "can.logger ended before the sentinel"
            found = PRINTED_ID.search(line)
            if found is None:
                continue
            fid = int(found.group(1), 16)
            if fid == SENTINEL_ID:
                return ids
            ids.append(fid)

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        if self.proc.stderr is not None:
            self.proc.stderr.close()
        if self.proc.stdout is not None:
            self.proc.stdout.close()


@pytest.fixture
def listener(fresh_hub: str) -> Iterator[Listener]:
    running = Listener(fresh_hub)
    try:
        running.wait_connected()
        yield running
    finally:
        running.stop()


@pytest.mark.timeout(300)
def test_bus_frames_equal_an_independent_listeners_counts(
    fresh_hub: str, listener: Listener, tmp_path: Path,
) -> None:
    config = tmp_path / "designed.toml"
    text = config_text(ROOT / "bench_configs" / "paper_mpc_position_designed.toml")
    config.write_text(text, encoding="utf-8")
    out = tmp_path / "bench"
    proc = subprocess.run([*HIL, "bench", str(config), "--mode", "lockstep", "--duration",
                           "0.02", "-i", "remote", "-c", fresh_hub, "--out", str(out),
                           "--no-progress", "--no-plots"],
                          capture_output=True, text=True, timeout=240, check=False)
    assert proc.returncode == 0, proc.stderr
    with can.Bus(interface="remote", channel=fresh_hub, ignore_config=True) as bus:
        bus.send(can.Message(arbitration_id=SENTINEL_ID, data=b"end", is_extended_id=False))
    ids = listener.ids_until_sentinel()

    names = {m.frame_id: m.name for m in cantools.database.load_file(str(DBC)).messages}
    heard: dict[str, int] = {}
    for fid in ids:
        heard[names.get(fid, hex(fid))] = heard.get(names.get(fid, hex(fid)), 0) + 1
    counted = json.loads((out / "metrics.json").read_text())["bus"]["frames"]
    steps = 800  # 20 ms of 25 us periods
    assert heard["Measurement"] == counted["Measurement"] == steps
    assert heard["GateCommand"] == counted["GateCommand"] == steps
    assert counted["MoveStart"] >= 1  # the cycle's first move is inside 20 ms
    for name in EQUAL:
        assert heard.get(name, 0) == counted.get(name, 0), (name, heard, counted)
    for name in HEARTBEATS:
        assert counted[name] >= 1, name
        assert abs(heard.get(name, 0) - counted[name]) <= HEARTBEAT_EDGE, (name, heard,
                                                                          counted)
    # the listener heard nothing the DBC does not name (and no other bench on this hub)
    assert set(heard) <= set(names.values()), heard
