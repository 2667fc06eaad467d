"""``hil bench --watch-host``: host stalls watched beside a real-time run, the deadline
misses split into the host's and the bench's, and a slow firmware never excused."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from typing import TYPE_CHECKING

import pytest
from tomltext import set_keys

from hil.timing.stalls import read_stalls

if TYPE_CHECKING:
    from pathlib import Path

HIL = [sys.executable, "-m", "hil.cli.main"]


def _config(short_config, *, delay_us: float) -> Path:  # type: ignore[no-untyped-def]
    path = short_config("paper_mpc_realtime", duration=0.005, load_at=0.0025)  # 200 ticks
    path.write_text(set_keys(path.read_text(encoding="utf-8"), "timing", {
        "time_scale": "100.0",                 # 2.5 ms wall period: 0.5 s of wall time
        "extra_compute_delay_us": repr(delay_us), "watchdog_ticks": "100000",
        "max_deadline_miss_ratio": "1.0", "max_latency_p99_period_ratio": "1000.0",
        "max_tracking_ratio": "1000.0"}), encoding="utf-8")
    return path


@pytest.mark.timeout(300)
def test_a_slow_firmware_misses_are_never_the_hosts(short_config, tmp_path: Path) -> None:
    # 5 ms of extra compute against a 2.5 ms wall period: every answer is late by itself
    path = _config(short_config, delay_us=5000.0)
    out = tmp_path / "out"
    done = subprocess.run([*HIL, "bench", str(path), "--out", str(out), "--no-progress",
                           "--no-plots", "--watch-host"], capture_output=True, text=True,
                          timeout=240, check=False)
    assert done.returncode in (0, 1), done.stderr
    timing = json.loads((out / "timing.json").read_text())
    host = timing["host_stalls"]
    assert host["cpus"] == sorted(os.sched_getaffinity(0))
    if not host["watched"]:  # no SCHED_FIFO here: said, and nothing explained
        assert os.geteuid() != 0
        assert host["deadline_misses_by_host"] is None
        return
    stalls = [st for cpu in host["cpus"]
              for st in read_stalls(out / "host_stalls" / f"stalls-{cpu}.txt")]
    assert host["stalls"] == len(stalls)
    misses = timing["deadline_misses"]
    assert misses >= 100  # the firmware is twice too slow: most ticks miss
    # the round trip's median exceeds the period, so no miss may be put on the host
    assert timing["latency_us"]["p50"] > 2500.0
    assert host["deadline_misses_by_host"] == 0
    assert host["deadline_misses_unexplained"] == misses
    assert "unexplained" in done.stdout


@pytest.mark.not_real_time  # refused in lockstep before any run
def test_watch_host_is_refused_outside_real_time(short_config, tmp_path: Path) -> None:
    path = short_config("paper_mpc_position_designed", duration=0.001)
    done = subprocess.run([*HIL, "bench", str(path), "--mode", "lockstep", "--out",
                           str(tmp_path / "out"), "--watch-host"], capture_output=True,
                          text=True, timeout=120, check=False)
    assert done.returncode == 2
    assert "--watch-host" in done.stderr
    assert "Traceback" not in done.stderr
