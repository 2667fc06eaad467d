"""The flood node (hil.runtime.babble) records its frames in the plant's clock."""

from __future__ import annotations

import time
from pathlib import Path

import can

from hil.config import BenchConfig
from hil.faults.schedule import parse_cli_fault
from hil.link.codec import Codec
from hil.runtime.babble import BabbleNode

CONFIG = Path(__file__).resolve().parents[2] / "bench_configs" / "paper_mpc_realtime.toml"


def test_flood_frames_are_recorded_at_the_plant_step_the_bench_saw() -> None:
    """The flood keeps its window by its own clock (wall time / time_scale), but records
    every frame at the plant's step as the bench last saw it. Host stalls move the two
    clocks apart, and the receivers' events carry the plant's steps: a record on the
    flood's own clock could then come after the rejections it caused, and the fault report
    found the flood undetected (it happened once in CI). Here the plant is "seen" at step
    5000 while the flood's own clock is below step 400 (10 ms of wall time at
    time_scale 1000): the records say 5000."""
    config = BenchConfig.from_toml(CONFIG).with_time_scale(1000.0).with_faults([
        parse_cli_fault("babble@0+1:rate_hz=2000,target=Measurement,payload=zeros")])
    with can.Bus(interface="virtual", channel="babble-test", receive_own_messages=False) as bus, \
            can.Bus(interface="virtual", channel="babble-test") as listener:
        node = BabbleNode(config, bus, Codec(node_id=1))
        node.plant_step = 5000
        node.start()
        time.sleep(0.01)
        node.stop()
        frames = 0
        while listener.recv(0.0) is not None:
            frames += 1
    record = node.as_dict()["entries"][0]
    assert frames >= 5
    assert record["frames_affected"] == frames
    period = config.control_period
    assert record["first_injected_s"] == 5000 * period
    assert record["last_injected_s"] == 5000 * period
