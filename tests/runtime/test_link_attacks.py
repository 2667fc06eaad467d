"""Bad frames on a live bus: counted, never believed; invalid measurements -> safe state.

* The firmware node on a ``virtual`` bus: ``[link] max_invalid_measurements`` corrupt
  measurement frames in a row make it send one command with ``enable = 0`` (echoing the
  measurement it expected next) and stop commanding; one fewer does not.
* A live lockstep bench on the embedded hub, with random frames on both heartbeat ids
  (laid out so the old, unprotected layout decoded them as a FAULT) and a valid-CRC
  FirmwareHeartbeat FAULT out of sequence: the bench runs to the end, equal to its
  offline twin bit for bit, and every such frame is counted.
"""

from __future__ import annotations

import json
import queue
import subprocess
import sys
import threading
import time
import uuid
from contextlib import contextmanager
from typing import TYPE_CHECKING

import can
import numpy as np
import pytest
from tomltext import set_keys
from twins import assert_columns_equal, offline_trace

from firmware_model.drive import DriveCommand, StateCommand
from firmware_model.signals import GateCommand, Measurement
from hil.config import BenchConfig
from hil.link.bus import make_message
from hil.link.codec import FIRMWARE_HEARTBEAT, MEASUREMENT, PLANT_HEARTBEAT, Codec
from hil.link.errors import FrameError
from hil.link.frames import BenchCommand, BenchControl, Heartbeat, NodeRole, NodeState
from hil.link.hub import EmbeddedHub
from hil.runtime.firmware_node import FirmwareNode

if TYPE_CHECKING:
    from collections.abc import Iterator
    from pathlib import Path

HIL = [sys.executable, "-m", "hil.cli.main"]
ERROR_FRAMES = 7


def _with_link(short_config, **keys: int) -> Path:  # type: ignore[no-untyped-def]
    path: Path = short_config("paper_mpc_position_designed")
    text = set_keys(path.read_text(encoding="utf-8"), "link",
                    {k: str(v) for k, v in keys.items()})
    path.write_text(text, encoding="utf-8")
    return path


class _Peer:
    """The test's end of a virtual bus: send frames, collect decoded commands/heartbeats."""

    def __init__(self, channel: str, codec: Codec) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
        self.codec = codec
        self.frames: queue.Queue[object] = queue.Queue()
        self.notifier = can.Notifier(self.bus, [self._on], timeout=0.02)

    def _on(self, msg: can.Message) -> None:
        try:
            self.frames.put(self.codec.decode(msg.arbitration_id, bytes(msg.data)).payload)
        except FrameError:  # frames the codec rejects are not the peer's business
            return

    def send(self, frame: tuple[int, bytes]) -> None:
        self.bus.send(make_message(*frame))

    def command(self, timeout: float) -> GateCommand | None:
        """The next gate command within ``timeout`` s (heartbeats skipped), else None."""
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            try:
                payload = self.frames.get(timeout=left)
            except queue.Empty:
                return None
            if isinstance(payload, GateCommand):
                return payload
        return None

    def close(self) -> None:
        self.notifier.stop()
        self.bus.shutdown()


@contextmanager
def _served(config: BenchConfig, *, realtime: bool = False) -> Iterator[
        tuple[FirmwareNode, _Peer, Codec]]:
    """A FirmwareNode serving a fresh ``virtual`` channel in a thread, and the test's peer
    on it; on leaving, the peer sends STOP and the node's thread has ended."""
    codec = Codec()
    channel = f"hil-i10-link-{uuid.uuid4().hex}"
    node_bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    peer = _Peer(channel, codec)
    node = FirmwareNode(config, node_bus, codec, peer_timeout=30.0, realtime=realtime)
    thread = threading.Thread(target=node.run, daemon=True)
    thread.start()
    try:
        yield node, peer, codec
        peer.send(codec.encode_control(BenchControl(command=BenchCommand.STOP)))
        thread.join(10.0)
        assert not thread.is_alive()
    finally:
        peer.close()
        node_bus.shutdown()


@pytest.mark.timeout(120)
@pytest.mark.parametrize("invalid", [4, 5])
def test_invalid_measurements_in_a_row_request_the_safe_state(
        short_config, invalid: int) -> None:  # type: ignore[no-untyped-def]
    limit = 5
    config = BenchConfig.from_toml(_with_link(short_config, max_invalid_measurements=limit))
    # real time: a clean lockstep firmware never stops on invalid frames (its plant waits
    # for every answer; frames of another sender are only counted)
    with _served(config, realtime=True) as (node, peer, codec):
        meas_id = codec.frame_ids[MEASUREMENT]
        # the bench's side enables the drive (CiA 402) from step 0; a disabled drive answers
        # every measurement with Enable = 0
        peer.send(codec.motion.encode_state_command(
            StateCommand(command=DriveCommand.ENABLE, start_step=0)))
        peer.send(codec.encode_measurement(Measurement(0, 0, 0, 0)))
        first = peer.command(20.0)
        assert first is not None
        assert (first.counter, first.enable) == (0, True)
        good = codec.encode_measurement(Measurement(1, 0, 0, 0))[1]
        for j in range(invalid):  # bad CRCs: the frame of measurement 1, bytes 0-1 broken
            peer.send((meas_id, bytes([good[0] ^ (j + 1), good[1]]) + good[2:]))
        peer.send((meas_id, good))
        answer = peer.command(5.0)
        assert answer is not None
        if invalid < limit:  # one fewer: the stream goes on
            assert (answer.counter, answer.enable) == (1, True)
        else:  # the request echoes the measurement expected next; nothing follows
            assert (answer.counter, answer.enable) == (1, False)
            assert peer.command(0.5) is None  # measurement 1 itself is not answered
    counters = node.counters
    assert counters.corrupt == invalid
    assert counters.safe_state_requests == (1 if invalid >= limit else 0)
    assert (node.link.state is NodeState.SAFE_STATE) == (invalid >= limit)


@pytest.mark.timeout(120)
def test_a_forged_or_replayed_measurement_costs_itself_not_the_stream(
        short_config) -> None:  # type: ignore[no-untyped-def]
    """Before: after one valid-CRC measurement with counter +100 (or one old frame) every
    legitimate measurement was out of order, so the firmware never answered again (lockstep
    deadlocked, real time tripped the watchdog)."""
    config = BenchConfig.from_toml(short_config("paper_mpc_position_designed"))
    with _served(config) as (node, peer, codec):
        def meas(c: int) -> tuple[int, bytes]:
            return codec.encode_measurement(Measurement(c % 256, 0, 0, 0))

        answers = []
        for c in range(6):
            peer.send(meas(c))
            answer = peer.command(20.0)
            assert answer is not None, c
            answers.append(answer.counter)
            if c == 2:
                peer.send(meas(c + 100))  # forged: valid CRC, counter +100
                assert peer.command(0.3) is None
            if c == 4:
                peer.send(meas(1))  # replayed old frame
                assert peer.command(0.3) is None
        assert answers == [0, 1, 2, 3, 4, 5]  # every legitimate one answered
    counters = node.counters
    assert (counters.out_of_order, counters.lost, counters.gaps) == (2, 0, 0)
    assert node.firmware.gaps == (0, 0)  # the time base never jumped


@pytest.mark.timeout(120)
@pytest.mark.parametrize(("max_delta", "min_ok", "answered"), [
    (4, 2, [0, 2, 3, 4, 5, 6]),  # defaults: a gap of 2 is a loss, bridged
    (1, 3, [0, 5, 6]),  # no gap allowed: 2 opens a new sequence, adopted at its 3rd frame
    # (the stream was silent for longer than resync_silence_periods: each unanswered
    # frame waited 0.5 s)
])
def test_link_keys_set_the_firmware_receiver(short_config, max_delta: int, min_ok: int,
                                             answered: list[int]) -> None:  # type: ignore[no-untyped-def]
    path = _with_link(short_config, e2e_max_delta_counter=max_delta,
                      e2e_min_ok_to_valid=min_ok)
    config = BenchConfig.from_toml(path)
    got = []
    with _served(config, realtime=True) as (node, peer, codec):  # losses: real time
        for c in (0, 2, 3, 4, 5, 6):  # measurement 1 lost
            peer.send(codec.encode_measurement(Measurement(c, 0, 0, 0)))
            answer = peer.command(20.0 if c == 0 else 0.5)
            if answer is not None:
                got.append(answer.counter)
    assert got == answered
    gaps, periods = node.firmware.gaps
    if max_delta > 1:
        assert (gaps, periods) == (1, 1)  # 0 -> 2: one period bridged
    else:  # adopted at 5; a resync bridges at most e2e_max_delta_counter (1) period: the
        # counters say 4, but anyone can send any counter
        assert node.counters.resyncs == 1
        assert node.counters.sync == min_ok - 1
        assert (gaps, periods) == (0, 0)


@pytest.mark.timeout(600)
def test_forged_heartbeats_do_not_stop_a_live_bench(short_config, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path = short_config("paper_mpc_position_designed")
    # room for the forged frames below
    text = set_keys(path.read_text(encoding="utf-8"), "timing", {"max_frames_corrupt": "100000"})
    path.write_text(text, encoding="utf-8")
    # a forger within the run: it knows the run's E2E key (fixed here; another run's frames
    # fail E2E outright, tests/runtime/test_replay_attack.py)
    key = 0x2A17
    codec = Codec(e2e_key=key)
    rng = np.random.default_rng(10)
    forged: list[tuple[int, bytes]] = []
    for name, role in ((FIRMWARE_HEARTBEAT, 1), (PLANT_HEARTBEAT, 0)):
        for _ in range(20):
            # old layout: byte 0 = role | state << 4; state 6 = FAULT
            data = bytes([role | 6 << 4]) + rng.integers(0, 256, 7, dtype=np.uint8).tobytes()
            assert not codec.e2e[name].check(data)
            forged.append((codec.frame_ids[name], data))
    out = tmp_path / "bench"
    with EmbeddedHub() as hub:
        bus = can.Bus(interface="remote", channel=hub.channel, ignore_config=True)
        proc = subprocess.Popen(
            [*HIL, "bench", str(path), "--mode", "lockstep", "--out", str(out),
             "--no-progress", "-i", "remote", "-c", hub.channel, "--e2e-key", str(key)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            fw_hb = codec.frame_ids[FIRMWARE_HEARTBEAT]
            meas_id = codec.frame_ids[MEASUREMENT]
            running, hb_counter = False, None
            deadline = time.monotonic() + 300
            while (not running or hb_counter is None) and time.monotonic() < deadline:
                msg = bus.recv(0.5)
                if msg is None:
                    continue
                running |= msg.arbitration_id == meas_id
                if msg.arbitration_id == fw_hb:
                    hb_counter = codec.decode(fw_hb, bytes(msg.data)).counter
            assert running, "the bench never started"
            assert hb_counter is not None, "no firmware heartbeat"
            while (msg := bus.recv(0.0)) is not None:  # catch up: the newest counter
                if msg.arbitration_id == fw_hb:
                    hb_counter = codec.decode(fw_hb, bytes(msg.data)).counter
            assert hb_counter is not None
            # valid CRC, FAULT, counter half the range away from the real one (~10 Hz:
            # it moves by a few during the sends below): wrong sequence
            fault = codec.encode_heartbeat(Heartbeat(
                role=NodeRole.FIRMWARE, state=NodeState.FAULT, counter=(hb_counter + 128) % 256,
                dbc_hash=codec.layout_hash & 0xFFFF))
            for frame in [*forged[:20], fault, *forged[20:]]:
                bus.send(make_message(*frame))
                time.sleep(0.01)
            for _ in range(ERROR_FRAMES):  # CAN error frames (a controller in trouble)
                bus.send(can.Message(arbitration_id=0x20000004, is_error_frame=True,
                                     is_extended_id=True, data=bytes(8)))
                time.sleep(0.01)
            _, err = proc.communicate(timeout=300)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            bus.shutdown()
    # the run completes; its checks fail because frames of another sender were there
    assert proc.returncode == 1, err
    timing = json.loads((out / "timing.json").read_text())
    assert timing["completed"]
    # both nodes hear every frame on the hub; a node never hears its own heartbeat, so
    # the frames on its own id are a second sender's (named), the peer's are corrupt
    for rx in ("plant_rx", "firmware_rx"):
        assert timing["link"][rx]["corrupt"] == len(forged) // 2
    assert timing["second_sender"] == {"plant": {"PlantHeartbeat": 20},
                                       "firmware": {"FirmwareHeartbeat": 21}}
    assert any("second sender on the firmware's identifiers: FirmwareHeartbeat x21" in v
               for v in timing["violations"]), timing["violations"]
    # the valid-CRC FAULT: out of sequence for the plant, which follows the firmware's
    # heartbeats
    assert timing["link"]["plant_rx"]["out_of_order"] == 1, timing["link"]
    # the error frames: counted by both nodes, in timing.json and their summaries
    assert timing["frames_error"] == 2 * ERROR_FRAMES
    for node in ("plant", "firmware"):
        assert timing["link"][f"{node}_rx"]["error_frames"] == ERROR_FRAMES
        log = (out / "nodes" / f"{node}.log").read_text(encoding="utf-8")
        assert f"{ERROR_FRAMES} error frames" in log, log
    # and the run itself did not notice: the offline twin, bit for bit
    config = BenchConfig.from_toml(path)
    twin = offline_trace(config)
    with np.load(out / "trace.npz") as trace:
        assert_columns_equal(trace, twin)
