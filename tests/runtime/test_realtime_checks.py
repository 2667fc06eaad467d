"""Real-time mode: the timing checks can fail (slow firmware, lost frames, stopped firmware).

Short runs over the embedded hub; what is asserted is detection (counts, exit codes,
watchdog bound), never how fast this machine is.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from typing import TYPE_CHECKING

import numpy as np
import pytest
from tomltext import set_keys
from watchdog_rule import expected_trip

from hil.link.hub import EmbeddedHub
from hil.plant.layout import ROW_FIELDS
from hil.plant.params import LatchCause
from hil.store.records import NodeTables, column

if TYPE_CHECKING:
    from pathlib import Path

HIL = [sys.executable, "-m", "hil.cli.main"]
SPEC5_TIMING_KEYS = {
    "mode", "cycles", "period_us", "period_error_us", "latency_us", "compute_us",
    "histogram_us", "deadline_misses", "frames_lost", "frames_duplicate",
    "frames_out_of_order", "frames_corrupt", "thresholds", "passed", "violations",
}


def _realtime_config(short_config, tmp_path: Path, *, timing: dict[str, str],
                     faults: dict[str, int | float | str] | None = None,
                     duration: float = 0.01) -> Path:
    path = short_config("paper_mpc_realtime", duration=duration, load_at=duration / 2)
    text = set_keys(path.read_text(encoding="utf-8"), "timing", timing)
    if faults:
        text += "\n[[scenario.faults]]\n" + "".join(
            f"{k} = {v!r}\n" if not isinstance(v, str) else f'{k} = "{v}"\n'
            for k, v in faults.items())
    path.write_text(text, encoding="utf-8")
    return path


def _bench(path: Path, out: Path) -> tuple[subprocess.CompletedProcess[str], dict]:  # type: ignore[type-arg]
    proc = subprocess.run([*HIL, "bench", str(path), "--out", str(out), "--no-progress"],
                          capture_output=True, text=True, timeout=300, check=False)
    timing = json.loads((out / "timing.json").read_text()) if (out / "timing.json").exists() \
        else {}
    return proc, timing


@pytest.mark.timeout(300)
def test_realtime_run_writes_the_timing_report(short_config, tmp_path: Path) -> None:
    path = _realtime_config(short_config, tmp_path, timing={
        "time_scale": "40.0", "max_deadline_miss_ratio": "1.0", "watchdog_ticks": "100000",
        "max_latency_p99_period_ratio": "1000.0", "max_tracking_ratio": "1000.0"})
    proc, timing = _bench(path, tmp_path / "out")
    assert proc.returncode == 0, proc.stderr
    assert SPEC5_TIMING_KEYS <= timing.keys()
    assert timing["mode"] == "realtime"
    assert timing["cycles"] == 400
    assert timing["frames_lost"] == 0
    assert timing["frames_corrupt"] == 0
    assert timing["passed"] is True
    # absolute deadlines: the median tick period is the nominal one (1 ms), no drift
    assert timing["period_us"]["p50"] == pytest.approx(1000.0, rel=0.05)
    assert sum(timing["histogram_us"]["counts"]) > 0
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["steps"] == 400
    assert "offline_twin" in metrics


@pytest.mark.timeout(300)
def test_slow_firmware_misses_deadlines_and_fails_the_run(short_config, tmp_path: Path) -> None:
    path = _realtime_config(short_config, tmp_path, timing={
        "time_scale": "40.0", "extra_compute_delay_us": "2500.0", "watchdog_ticks": "100000"})
    proc, timing = _bench(path, tmp_path / "out")
    assert proc.returncode == 1, proc.stderr
    # a 2.5 ms step cannot answer within a 1 ms tick: most ticks miss
    assert timing["deadline_misses"] > 0.5 * timing["cycles"]
    assert any("deadline misses" in v for v in timing["violations"])
    assert timing["compute_us"]["p50"] >= 2500.0
    assert "timing check failed" in proc.stderr


@pytest.mark.timeout(300)
def test_a_firmware_more_than_256_periods_late_is_late_not_another_sender(
        short_config, tmp_path: Path) -> None:
    # a 5 ms step on a 1 ms tick over 800 ticks: the answer to measurement j comes ~4j ms
    # after it, so from j ~ 64 on an answer is more than 256 periods late and its 8-bit echo
    # fits a newer measurement too; the plant takes it for the oldest unanswered one it fits
    # (a firmware answers in order), so the lag is measured as it is, every tick after the
    # first few misses its deadline, and nothing is counted as lost or as a second sender's
    path = _realtime_config(short_config, tmp_path, duration=0.02, timing={
        "time_scale": "40.0", "extra_compute_delay_us": "5000.0", "watchdog_ticks": "100000"})
    proc, timing = _bench(path, tmp_path / "out")
    assert proc.returncode == 1, proc.stderr
    assert timing["cycles"] == 800
    assert timing["latency_us"]["max"] > 256 * 1000.0  # answers beyond the echo's lap
    assert timing["deadline_misses"] >= timing["cycles"] - 10
    for key in ("frames_lost", "frames_duplicate", "frames_out_of_order", "frames_corrupt",
                "stale_commands"):
        assert timing[key] == 0, (key, timing["link"])
    for violation in timing["violations"]:
        assert violation.startswith(("deadline misses", "latency p99", "position_error_rms",
                                     "speed_error_rms")), violation


@pytest.mark.timeout(300)
def test_frames_dropped_at_the_sender_show_up_as_injected_losses(
        short_config, tmp_path: Path) -> None:
    path = _realtime_config(short_config, tmp_path, timing={
        "time_scale": "40.0", "max_deadline_miss_ratio": "1.0", "watchdog_ticks": "100000",
        "max_latency_p99_period_ratio": "1000.0", "max_tracking_ratio": "1000.0"},
        faults={"kind": "drop", "start_s": 0.0, "every": 25, "target": "measurement"})
    proc, timing = _bench(path, tmp_path / "out")
    assert timing["cycles"] == 400
    # 16 frames never sent (k = 24, 49, ..., 399); the last one cannot be told from the
    # end of the stream, the other 15 are counted exactly -- and all of them are explained
    # by the schedule, so the loss threshold (0) is not violated
    assert timing["frames_lost"] == 15
    assert timing["link"]["firmware_rx"]["lost"] == 15
    assert timing["injected"]["lost"] == 15
    assert timing["unexplained"]["lost"] == 0, timing["violations"]
    assert not any("frames lost" in v for v in timing["violations"])
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["bus"]["frames"]["Measurement"] == 400 - 16
    assert metrics["fault_schedule"][0]["kind"] == "drop"
    assert metrics["faults"][0]["frames_affected"] == 16
    assert metrics["faults"][0]["detected_by"] == "firmware E2E receiver: Measurement lost"
    # the firmware's record keeps one row per control step (the lost ones padded)
    assert metrics["steps"] == 400


@pytest.mark.timeout(300)
def test_stopped_firmware_trips_the_plant_watchdog_within_its_bound(
        short_config, tmp_path: Path) -> None:
    watchdog = 20
    path = _realtime_config(short_config, tmp_path, duration=0.1, timing={
        "time_scale": "40.0", "watchdog_ticks": str(watchdog)})
    with EmbeddedHub() as hub:
        bus = ["-i", "remote", "-c", hub.channel]
        firmware = subprocess.Popen(
            [*HIL, "-v", "firmware", str(path), "--out", str(tmp_path / "fw"), *bus],
            stderr=subprocess.PIPE, text=True)
        plant = subprocess.Popen(
            [*HIL, "plant", str(path), "--out", str(tmp_path / "pl"), *bus],
            stderr=subprocess.PIPE, text=True)
        try:
            assert firmware.stderr is not None
            for line in firmware.stderr:
                if "first measurement, running" in line:
                    break
            firmware.send_signal(signal.SIGSTOP)  # a hung controller board
            _, plant_err = plant.communicate(timeout=120)
        finally:
            firmware.kill()
            firmware.wait()
            if plant.poll() is None:
                plant.kill()
    assert plant.returncode == 1, plant_err
    assert "watchdog tripped" in plant_err
    tables = NodeTables.open(tmp_path / "pl")
    timing = tables.plant_timing
    ticks = np.concatenate(list(tables.timing_column("tick")()))
    assert timing.watchdog_tick >= 0
    assert timing.watchdog_tick < 4000  # tripped long before the end of the run
    # it trips when the ticks since the first unanswered measurement gave the firmware
    # `watchdog` periods to answer in: exactly `watchdog` ticks when the plant kept time
    # (a tick late by half a period or more, the machine's, counts for less)
    assert timing.watchdog_tick == expected_trip(ticks, timing.last_answered,
                                                  watchdog, period=1e-3)
    assert timing.watchdog_tick - 1 - timing.last_answered >= watchdog
    # the plant applied its safe state (the default short circuit) from the trip on and kept
    # stepping it for safe_hold_s = 5 ms (200 periods) so the trace shows the currents
    rows = NodeTables.open(tmp_path / "pl").rows
    latch = column(rows, ROW_FIELDS.index("latch"))
    assert latch.size == timing.watchdog_tick + 200
    assert np.all(latch[: timing.watchdog_tick] == 0)
    assert np.all(latch[timing.watchdog_tick:] == int(LatchCause.WATCHDOG))
    assert np.all(column(rows, ROW_FIELDS.index("vector"))[timing.watchdog_tick:] == 0)


@pytest.mark.timeout(300)
def test_a_stall_of_the_whole_machine_longer_than_the_watchdog_does_not_trip_it(
        short_config, tmp_path: Path) -> None:
    """Both nodes stopped at once for 5x the watchdog (SIGSTOP, as a hypervisor takes every CPU of a
    VM) and let go: the plant catches up with its ticks back to back and the firmware answers
    them; those ticks gave the firmware no time, so the watchdog does not trip and the run
    ends with every step done. The misses of the catch-up are counted, as misses."""
    # 10 ms periods, a watchdog of 0.5 s: this machine's own stalls (up to 0.22 s seen) do
    # not reach it, the 2.5 s one made here is 5x it
    watchdog = 50
    stall_s = 2.5
    path = _realtime_config(short_config, tmp_path, duration=0.02, timing={
        "time_scale": "400.0", "watchdog_ticks": str(watchdog),
        "max_deadline_miss_ratio": "1.0", "max_latency_p99_period_ratio": "1000.0",
        "max_tracking_ratio": "1000.0"})
    with EmbeddedHub() as hub:
        bus = ["-i", "remote", "-c", hub.channel]
        # one process group: a single kill() stops (and resumes) both at the same instant
        firmware = subprocess.Popen(
            [*HIL, "-v", "firmware", str(path), "--out", str(tmp_path / "fw"), *bus],
            stderr=subprocess.PIPE, text=True, process_group=0)
        plant = subprocess.Popen(
            [*HIL, "plant", str(path), "--out", str(tmp_path / "pl"), *bus],
            stderr=subprocess.PIPE, text=True, process_group=firmware.pid)
        try:
            assert firmware.stderr is not None
            for line in firmware.stderr:
                if "first measurement, running" in line:
                    break
            time.sleep(1.5)  # into the run (800 ticks of 10 ms)
            os.killpg(firmware.pid, signal.SIGSTOP)
            time.sleep(stall_s)
            os.killpg(firmware.pid, signal.SIGCONT)
            _, plant_err = plant.communicate(timeout=120)
            firmware.communicate(timeout=60)
        finally:
            for proc in (firmware, plant):
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
    tables = NodeTables.open(tmp_path / "pl")
    timing = tables.plant_timing
    ticks = np.concatenate(list(tables.timing_column("tick")()))
    assert "watchdog tripped" not in plant_err, plant_err
    assert timing.watchdog_tick == -1
    assert timing.cycles == 800
    # the stall is in the ticks: one interval of about stall_s, then the catch-up
    gaps = np.diff(ticks)
    longest = int(np.argmax(gaps))
    assert gaps[longest] >= 0.9 * stall_s
    behind = round(gaps[longest] / 10e-3)
    assert behind > watchdog  # more ticks than the watchdog's went by without a command
    assert timing.deadline_misses >= watchdog
