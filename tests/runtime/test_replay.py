"""`hil replay`: a recorded lockstep run replays exactly; one changed gate frame (CRC fixed up
with the real E2E code) is reported at that frame; `--to-bus` plays a recording onto a hub."""

from __future__ import annotations

import subprocess
import sys
import time
from typing import TYPE_CHECKING

import can
import pytest

from firmware_model.signals import GateCommand
from hil.link.bus import open_bus
from hil.link.codec import Codec
from tests.runkey import run_key

if TYPE_CHECKING:
    from pathlib import Path

    from hilcli import HilCli

HIL = [sys.executable, "-m", "hil.cli.main"]
CHANGED_STEP = 300  # a gate frame in the middle of the ramp (counter 300 % 256 = 44)


def _with_changed_gate(src: Path, dst: Path, step: int) -> tuple[int, int, int]:
    """Copy ``src`` to ``dst`` (format by extension) with the gate frame answering the
    ``step``-th measurement carrying another vector; returns (counter, old, new)."""
    codec = Codec(e2e_key=run_key(src.parent))  # the recorded run's key
    gate_id = codec.frame_ids["GateCommand"]
    seen = -1
    changed: tuple[int, int, int] | None = None
    with can.Logger(str(dst)) as writer:
        for original in can.LogReader(str(src)):
            msg = original
            if msg.arbitration_id == gate_id:
                seen += 1
                if seen == step:
                    frame = codec.decode(gate_id, bytes(msg.data))
                    cmd = frame.payload
                    assert isinstance(cmd, GateCommand)
                    new = (cmd.vector + 3) % 7  # another active or zero vector, never 7
                    assert new != cmd.vector
                    # same E2E counter, CRC recomputed by the codec's profile 5
                    fid, data = codec.encode_command(
                        GateCommand(cmd.counter, new), counter=frame.counter
                    )
                    assert codec.decode(fid, data).payload == GateCommand(cmd.counter, new)
                    msg = can.Message(
                        timestamp=msg.timestamp,
                        arbitration_id=fid,
                        data=data,
                        is_extended_id=False,
                        channel=msg.channel,
                    )
                    changed = (cmd.counter, cmd.vector, new)
            writer.on_message_received(msg)
    assert changed is not None
    return changed


@pytest.mark.timeout(600)
def test_recorded_lockstep_run_replays_exactly(
    recorded_lockstep: tuple[Path, Path], tmp_path: Path, hil_cli: HilCli
) -> None:
    config, log = recorded_lockstep
    proc = hil_cli("replay", str(config), str(log))
    assert proc.returncode == 0, proc.stderr
    assert "exact, 800 commands reproduced over 800 measurements" in proc.stdout
    # the same frames in candump format replay exactly too (read by can.LogReader)
    candump = tmp_path / "bus.log"
    with can.Logger(str(candump)) as writer:
        for msg in can.LogReader(str(log)):
            writer.on_message_received(msg)
    # away from its run's manifest.json: the key is given, and without it every frame fails
    proc = hil_cli("replay", str(config), str(candump), "--e2e-key", str(run_key(log.parent)))
    assert proc.returncode == 0, proc.stderr
    proc = hil_cli("replay", str(config), str(candump))
    assert proc.returncode == 2, proc.stderr
    assert "wrong --e2e-key? the run's key is in its manifest.json" in proc.stderr


@pytest.mark.timeout(600)
def test_one_changed_gate_frame_is_reported_at_that_frame(
    recorded_lockstep: tuple[Path, Path], tmp_path: Path, hil_cli: HilCli
) -> None:
    config, log = recorded_lockstep
    changed = tmp_path / "changed.log"
    counter, old, new = _with_changed_gate(log, changed, CHANGED_STEP)
    proc = hil_cli("replay", str(config), str(changed), "--e2e-key", str(run_key(log.parent)))
    assert proc.returncode == 1, proc.stderr
    line = proc.stderr.splitlines()[0]
    assert f"step {CHANGED_STEP} (t = {CHANGED_STEP * 25e-6:.6f} s, counter {counter}," in line
    assert f"recorded vector {new}, model vector {old}" in line
    assert f"model cost of {new}:" in line
    assert f"{CHANGED_STEP} commands matched before it" in proc.stderr


def test_unreadable_recordings_and_misplaced_bus_options_exit_2(
    recorded_lockstep: tuple[Path, Path], tmp_path: Path, hil_cli: HilCli
) -> None:
    config, log = recorded_lockstep
    garbage = tmp_path / "garbage.blf"
    garbage.write_bytes(b"not a BLF file at all" * 10)
    empty = tmp_path / "empty.asc"
    empty.write_text("", encoding="utf-8")
    unknown = tmp_path / "bus.xyz"
    unknown.write_text("x", encoding="utf-8")
    for path in (tmp_path / "missing.asc", garbage, empty, unknown):
        proc = hil_cli("replay", str(config), str(path))
        assert proc.returncode == 2, (path, proc.stderr)
        assert proc.stderr.startswith("error: ")
        assert str(path) in proc.stderr
        assert "Traceback" not in proc.stderr
    proc = hil_cli("replay", str(config), str(log), "-i", "virtual")
    assert proc.returncode == 2
    assert "only apply with --to-bus" in proc.stderr


@pytest.mark.timeout(300)
def test_to_bus_plays_the_recording_at_its_timing(
    recorded_lockstep: tuple[Path, Path], fresh_hub: str
) -> None:
    config, log = recorded_lockstep
    frames = list(can.LogReader(str(log)))
    span = frames[-1].timestamp - frames[0].timestamp
    listener = open_bus("remote", fresh_hub)
    try:
        start = time.monotonic()
        proc = subprocess.Popen(
            [*HIL, "replay", str(config), str(log), "--to-bus", "-i", "remote", "-c", fresh_hub],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        got: list[can.Message] = []
        first = last = 0.0
        while len(got) < len(frames) and time.monotonic() - start < 240:
            msg = listener.recv(1.0)
            if msg is not None:
                last = time.monotonic()
                first = first or last
                got.append(msg)
        out, err = proc.communicate(timeout=60)
    finally:
        listener.shutdown()
    assert proc.returncode == 0, err
    assert f"sent {len(frames)} frames" in out
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == [
        (m.arbitration_id, bytes(m.data)) for m in frames
    ]
    # recorded timing: the frames arrive over the recorded span, not in a burst (the hub's
    # relaying adds at most a few 100 ms here; it cannot make the span shorter)
    assert last - first >= 0.9 * span


def test_to_bus_on_a_physical_interface_needs_arm(
    recorded_lockstep: tuple[Path, Path], hil_cli: HilCli
) -> None:
    config, log = recorded_lockstep
    proc = hil_cli(
        "replay", str(config), str(log), "--to-bus", "-i", "socketcan", "-c", "can0")
    assert proc.returncode == 2
    assert "--arm" in proc.stderr
