"""The flood node (hil.runtime.babble) records its frames in the plant's clock."""

from __future__ import annotations

import time
from pathlib import Path

import can

from firmware_model.signals import Measurement
from hil.config import BenchConfig
from hil.faults.schedule import parse_cli_fault
from hil.link.bus import make_message
from hil.link.codec import Codec
from hil.link.receiver import FrameReceiver
from hil.runtime.babble import BabbleNode

CONFIG = Path(__file__).resolve().parents[2] / "bench_configs" / "paper_mpc_realtime.toml"


def test_flood_frames_are_recorded_at_the_plant_step_they_followed_on_the_bus() -> None:
    """The flood keeps its window by its own clock (wall time / time_scale), but records
    every frame at the step of the plant's last measurement before it on the bus, as the
    bench's monitor reads them, whenever it reads them. Host stalls move the two clocks
    apart, the monitor may read late, and the plant's own faults repeat, replay or leave
    out measurements; the receivers' events carry the plant's steps, so the records must
    too (a record on another clock could come after the rejections it caused, and the
    fault report found the flood undetected: it happened in CI). Here the plant's
    measurements 0..4999 pass the monitor, with a repeat, an old frame replayed and 20
    measurements left out, while the flood's own clock is below step 400 (10 ms of wall
    time at time_scale 1000): the records say 5019, the last measurement's step."""
    config = BenchConfig.from_toml(CONFIG).with_time_scale(1000.0).with_faults([
        parse_cli_fault("babble@0+1:rate_hz=2000,target=Measurement,payload=zeros")])
    plant = Codec(node_id=1)
    with can.Bus(interface="virtual", channel="babble-test", receive_own_messages=False) as bus, \
            can.Bus(interface="virtual", channel="babble-test") as monitor:
        node = BabbleNode(config, bus, Codec(node_id=1))
        receiver = FrameReceiver(Codec(node_id=1))  # the bench monitor's
        for k in (*range(4000), 3999, 3990, *range(4000, 4500), *range(4520, 5020)):
            msg = make_message(*plant.encode_measurement(Measurement(k & 0xFF, 0, 0, 0)))
            assert not node.observe(msg, receiver.handle_message(msg))
        assert node.plant_step == 5019
        node.start()
        time.sleep(0.01)
        node.stop()
        frames = 0
        while (msg := monitor.recv(0.0)) is not None:
            assert node.observe(msg, receiver.handle_message(msg))  # told from the plant's
            frames += 1
    record = node.as_dict()["entries"][0]
    assert frames >= 5
    assert record["frames_affected"] == frames
    period = config.control_period
    assert record["first_injected_s"] == 5019 * period
    assert record["last_injected_s"] == 5019 * period
