"""The bench on a real SocketCAN vcan0: lockstep equals its offline twin; real time runs.

One lockstep and one real-time bench run per session (imports are ~10x slower inside the
CI VM; the lockstep one, ``vcan_lockstep_run`` of tests/vcan/conftest.py, also serves
test_vcan_frames_candump.py and test_vcan_shadow.py); correctness is exact, timing only what
an emulated VM can honestly hold.
"""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can
import numpy as np
import pytest
from twins import assert_columns_equal

if TYPE_CHECKING:
    from .conftest import VcanLockstepRun

pytestmark = pytest.mark.vcan

CONFIG = Path(__file__).resolve().parents[1] / "data" / "vcan_short_mpc.toml"
HIL = [sys.executable, "-m", "hil.cli.main"]


def _run_bench(out: Path, vcan_channel: str, *extra: str, timeout: float) -> dict[str, Any]:
    proc = subprocess.run(
        [*HIL, "bench", str(CONFIG), "--out", str(out), "-i", "socketcan", "-c", vcan_channel,
         "--no-progress", "--no-plots", "--log", str(out / "bus.log"), *extra],
        capture_output=True, text=True, timeout=timeout, check=False)
    return {"returncode": proc.returncode, "stderr": proc.stderr, "out": out}


@pytest.fixture(scope="session")
def realtime_run(tmp_path_factory: pytest.TempPathFactory, vcan_channel: str,
                 timing_slack: float) -> dict[str, Any]:
    # 2 ms wall period here, 20 ms inside the emulated VM: at 10 ms the VM's firmware (plain
    # Python under software emulation) fell up to 2.5 s behind (1198 of 1200 deadlines
    # missed), near the 256 measurements a socket's receive queue holds before the kernel
    # drops frames; at 20 ms its lag stayed under 1 s (tests/data/vcan_short_mpc.toml)
    scale = 80.0 * timing_slack
    return _run_bench(tmp_path_factory.mktemp("realtime"), vcan_channel, "--mode", "realtime",
                      "--time-scale", str(scale), timeout=120 * timing_slack)


@pytest.mark.timeout(1800)  # the first one runs the session's bench, shadow, candump
def test_lockstep_bench_on_vcan_equals_offline_twin(vcan_lockstep_run: VcanLockstepRun
                                                    ) -> None:
    from hil.config import BenchConfig
    from hil.report.metrics import compute_metrics
    from hil.report.outputs import trace_arrays
    from hil.runtime.offline import simulate

    assert vcan_lockstep_run.returncode == 0, vcan_lockstep_run.stderr
    out = vcan_lockstep_run.out
    bench = json.loads((out / "metrics.json").read_text())
    assert bench["bus"]["interface"] == "socketcan"
    config = BenchConfig.from_toml(CONFIG)
    twin = simulate(config)
    offline = compute_metrics(config, twin.plant, twin.samples, twin.firmware, twin.loop_wall_s)
    for key, value in offline.items():
        if key not in ("firmware_step_median_us", "loop_wall_s"):
            assert bench[key] == value, key
    columns = trace_arrays(config, twin.plant, twin.firmware)
    with np.load(out / "trace.npz") as trace:
        assert_columns_equal(trace, columns)


@pytest.mark.timeout(1800)  # the first one runs the session's bench, shadow, candump
def test_lockstep_frames_on_vcan_have_consecutive_counters(vcan_lockstep_run: VcanLockstepRun
                                                           ) -> None:
    from hil.config import BenchConfig
    from hil.link.codec import Codec
    from tests.runkey import run_key

    assert vcan_lockstep_run.returncode == 0, vcan_lockstep_run.stderr
    out = vcan_lockstep_run.out
    steps = BenchConfig.from_toml(CONFIG).steps
    codec = Codec(e2e_key=run_key(out))  # the run's key, from its manifest.json
    counters: dict[str, list[int]] = {"Measurement": [], "GateCommand": []}
    for msg in can.LogReader(str(out / "bus.log")):  # candump -L format, written by can.Logger
        name = codec.names.get(msg.arbitration_id)
        if name in counters:
            frame = codec.decode(msg.arbitration_id, bytes(msg.data), msg.timestamp)
            counters[name].append(frame.counter)
    for name, seq in counters.items():
        assert len(seq) == steps, name
        assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(seq)), name
    timing = json.loads((out / "timing.json").read_text())
    assert timing["passed"] is True
    assert timing["frames_lost"] == 0
    assert timing["frames_corrupt"] == 0


def test_short_realtime_run_on_vcan(realtime_run: dict[str, Any]) -> None:
    from hil.config import BenchConfig
    from hil.link.codec import Codec

    out: Path = realtime_run["out"]
    # exit 1 is allowed only for deadline/latency limits an emulated VM may not hold
    assert realtime_run["returncode"] in (0, 1), realtime_run["stderr"]
    timing = json.loads((out / "timing.json").read_text())
    steps = BenchConfig.from_toml(CONFIG).steps
    assert timing["mode"] == "realtime"
    assert timing["cycles"] == steps
    assert timing["frames_lost"] == 0
    assert timing["frames_corrupt"] == 0
    # however late the answers came, none was counted as repeated or a second sender's
    assert timing["frames_duplicate"] == timing["frames_out_of_order"] == 0, timing["link"]
    assert timing["stale_commands"] == 0
    assert timing["watchdog_tripped_at_cycle"] is None
    # paced on the wall clock, by the kernel's own time stamps: tick k is never before
    # t0 + k periods, so the measurements on vcan0 span at least the schedule (a slower VM
    # only makes the span longer; the same config in lockstep takes a fraction of it). How
    # closely the VM keeps each period is a benchmark's figure, not this test's
    meas_id = Codec().frame_ids["Measurement"]
    stamps = [msg.timestamp for msg in can.LogReader(str(out / "bus.log"))
              if msg.arbitration_id == meas_id]
    assert len(stamps) == steps
    assert stamps[-1] - stamps[0] >= 0.9 * (steps - 1) * timing["nominal_period_us"] * 1e-6
    for violation in timing["violations"]:
        assert violation.startswith(("deadline misses", "latency p99", "period error",
                                     "position_error_rms", "speed_error_rms")), violation
