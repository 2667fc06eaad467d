"""`hil dashboard --log`: a passive recording of any bus, in simulated or wall time."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import can
import pytest

from firmware_model.signals import GateCommand, Measurement
from hil.link.bus import make_message
from hil.link.hub import EmbeddedHub

if TYPE_CHECKING:
    from hil.link.codec import Codec

HIL = [sys.executable, "-m", "hil.cli.main"]
FOC = Path(__file__).resolve().parents[2] / "bench_configs" / "paper_foc.toml"


@pytest.mark.timeout(120)
def test_dashboard_records_what_it_sees(codec: Codec, tmp_path: Path) -> None:
    log = tmp_path / "seen.csv"
    with EmbeddedHub() as hub:
        proc = subprocess.Popen(
            [*HIL, "dashboard", str(FOC), "-i", "remote", "-c", hub.channel, "--duration", "6",
             "--no-keys", "--log", str(log)],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        bus = can.Bus(interface="remote", channel=hub.channel, ignore_config=True)
        sent: list[tuple[int, bytes]] = []
        try:
            k = 0
            while proc.poll() is None:
                for frame in (codec.encode_measurement(Measurement(k & 0xFF, 96, -64, k)),
                              codec.encode_command(GateCommand(k & 0xFF, 7))):
                    bus.send(make_message(*frame))
                    sent.append(frame)
                k += 1
                time.sleep(0.005)
        finally:
            bus.shutdown()
        _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    frames = list(can.LogReader(str(log)))
    assert len(frames) > 20
    got = [(m.arbitration_id, bytes(m.data)) for m in frames]
    start = sent.index(got[0])
    assert got == sent[start:start + len(got)]  # in order, none lost, none invented
    # the config is lockstep: simulated time, one FOC period (100 µs) per measurement
    meas = [m.timestamp for m in frames if m.arbitration_id == codec.frame_ids["Measurement"]]
    assert meas == pytest.approx([i * 1e-4 for i in range(len(meas))], abs=1.01e-6)
