"""Link faults in real time (two processes over the embedded hub): every kind in its own
window of one run, each detected by the receiver it targets, its held vectors in the true
trace, and the receivers' counts exactly the injected ones (nothing unexplained)."""

from __future__ import annotations

import json
import subprocess
import sys
from typing import TYPE_CHECKING

import numpy as np
import pytest
from tomltext import set_keys

if TYPE_CHECKING:
    from pathlib import Path

HIL = [sys.executable, "-m", "hil.cli.main"]

SCHEDULE = [  # 1 ms windows 1 ms apart: each detection belongs to one fault
    "drop@0.002+0.001:every=5,target=measurement",
    "drop@0.004+0.001:every=5,target=command",
    "delay@0.006+0.001:periods=2,target=command",
    "duplicate@0.008+0.001:every=3,target=measurement",
    "reorder@0.010+0.001:every=4,target=command",
    "corrupt_crc@0.012+0.001:every=4,target=measurement",
    "stale_counter@0.014+0.001:every=4,target=command",
    "replay@0.016+0.001:every=4,age=10,target=measurement",
    "silence@0.018+0.0005:target=measurement",
    "babble@0.020+0.004:rate_hz=400,target=Measurement,payload=zeros",
]

DETECTED_BY = {
    0: "firmware E2E receiver: Measurement lost",
    1: "plant E2E receiver: GateCommand lost",
    2: "not detected",
    3: "firmware E2E receiver: Measurement rejected",
    4: "plant E2E receiver: GateCommand lost",
    5: "firmware E2E receiver: Measurement rejected",
    6: "plant E2E receiver: GateCommand rejected",
    7: "firmware E2E receiver: Measurement rejected",
    # 0.5 ms of silence = 20 measurements: a jump beyond e2e_max_delta_counter (4) is a
    # wrong sequence (AUTOSAR), the stream resynchronised after e2e_min_ok_to_valid frames
    8: "firmware E2E receiver: Measurement rejected",
    9: "firmware E2E receiver: Measurement rejected",
}


def _events(out: Path, item: dict) -> list[dict]:  # type: ignore[type-arg]
    nodes = [json.loads((out / "nodes" / f"{n}_faults.json").read_text())
             for n in ("plant", "firmware")]
    lo, hi = item["start_s"] - 0.001, item["start_s"] + 0.003
    return [e for node in nodes for e in node["detected"] if lo <= e["t_s"] <= hi]


@pytest.mark.timeout(400)
def test_every_link_kind_in_real_time(short_path, tmp_path: Path) -> None:
    config = short_path("paper_mpc_realtime", duration=0.03)
    text = set_keys(config.read_text(encoding="utf-8"), "safety",
                    {"missed_command": '"zero"'})
    text = set_keys(text, "timing", {
        "time_scale": "40.0", "max_deadline_miss_ratio": "1.0", "watchdog_ticks": "1000",
        "max_latency_p99_period_ratio": "1000.0", "max_tracking_ratio": "1000.0"})
    config.write_text(text, encoding="utf-8")
    out = tmp_path / "out"
    argv = [*HIL, "bench", str(config), "--out", str(out), "--no-progress", "--mode",
            "realtime"]
    for fault in SCHEDULE:
        argv += ["--fault", fault]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=360, check=False)
    assert (out / "timing.json").exists(), proc.stderr
    timing = json.loads((out / "timing.json").read_text())
    metrics = json.loads((out / "metrics.json").read_text())
    assert timing["cycles"] == 1200
    # every frame the receivers counted as lost, duplicate, out of order or corrupt was put
    # there by the schedule
    assert timing["unexplained"] == dict.fromkeys(
        ("lost", "duplicate", "out_of_order", "corrupt"), 0), timing["injected"]
    assert timing["injected"]["corrupt"] > 0
    assert timing["injected"]["lost"] > 0
    assert proc.returncode == 0, proc.stderr
    faults = metrics["faults"]
    assert faults == timing["faults"]
    for index, expected in DETECTED_BY.items():
        item = faults[index]
        assert item["frames_affected"] > 0, item
        assert item["detected_by"] == expected, (item, timing["latency_us"],
                                                 _events(out, item))
        start, end = item["start_s"], item["start_s"] + item["duration_s"]
        assert start <= item["injected_at_s"] < end, item
        if item["detected_at_s"] is not None:
            assert item["detected_at_s"] >= item["injected_at_s"], item
    # the babble flood: 400 frames per wall second for 4 ms x 40 = 0.16 s
    assert 0.5 * 64 <= faults[9]["frames_affected"] <= 1.5 * 64
    # physical effect: a measurement the plant did not send has no answer, so no tick ever
    # applies a command answering it, and the tick after it (actuation delay 1) gets no fresh
    # command: the plant applies [safety] missed_command (default zero: vector 000)
    plant_faults = json.loads((out / "nodes" / "plant_faults.json").read_text())
    # a dropped command leaves the next tick without its answer: a deadline miss, and the
    # schedule's (timing.json deadline_misses_by_faults), not the bench's
    firmware_faults = json.loads((out / "nodes" / "firmware_faults.json").read_text())
    lost_commands = next(e for e in firmware_faults["entries"] if e["index"] == 1)["steps"]
    miss_ticks = json.loads((out / "nodes" / "plant_status.json").read_text())[
        "deadline_miss_ticks"]
    assert len(lost_commands) == 40 // 5
    assert all(s + 1 in miss_ticks for s in lost_commands), (lost_commands, miss_ticks)
    assert len(lost_commands) <= timing["deadline_misses_by_faults"] <= timing["deadline_misses"]
    dropped = next(e for e in plant_faults["entries"] if e["index"] == 0)["steps"]
    assert len(dropped) == 40 // 5
    answered = plant_faults["applied_answer"]
    assert len(answered) == 1200
    with np.load(out / "trace.npz") as trace:
        vector = trace["vector"]
    for k in dropped:
        assert k not in answered
        assert answered[k + 1] <= k - 1  # held (or an older one, if late)
        if answered[k + 1] == answered[k]:  # nothing newer arrived by then
            assert vector[k + 1] == 0, k
