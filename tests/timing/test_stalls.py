"""Host-stall accounting: which deadline misses the machine explains."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil.timing.stalls import (
    Stall,
    explain_misses,
    merged,
    read_stalls,
    stolen_s,
    with_aftermath,
)


def test_stalls_of_all_cpus_merge_into_disjoint_spans() -> None:
    stalls = [Stall(0, 1.000, 1.004), Stall(1, 1.003, 1.010), Stall(0, 2.0, 2.001),
              Stall(1, 0.5, 0.6)]
    spans = merged(stalls)
    assert spans == [(0.5, 0.6), (1.0, 1.01), (2.0, 2.001)]
    assert stolen_s(spans, 0.55, 1.005) == pytest.approx(0.05 + 0.005, abs=1e-12)
    assert stolen_s(spans, 3.0, 4.0) == 0.0


def test_a_miss_is_the_hosts_only_when_the_stall_left_too_little_of_its_window() -> None:
    period, p50 = 10e-3, 1e-3  # a window answers when >= 1 ms of it is left to the bench
    ticks = [k * period for k in range(10)]
    late = [0.0] * 10
    spans = merged([Stall(0, 0.0305, 0.0399),    # 9.4 ms of tick 3 -> 4: 0.6 ms left
                    Stall(1, 0.0605, 0.0650)])   # 4.5 ms of tick 6 -> 7: 5.5 ms left
    result = explain_misses([4, 7, 9], ticks, late, spans, wall_period_s=period,
                            latency_p50_s=p50)
    assert result.by_host == [4]
    assert result.unexplained == [7, 9]
    assert result.slack_s == pytest.approx(9e-3)


def test_ticks_catching_up_after_a_stall_are_the_hosts_misses() -> None:
    period, p50 = 10e-3, 1e-3
    # a 45 ms stall from 0.0205 s: ticks 3, 4, 5, 6 (due 0.03 ... 0.06) run back to back
    # at 0.0655 + 0.1 ms each; their windows are too short for any round trip
    ticks = [0.0, 0.01, 0.02, 0.0655, 0.0656, 0.0657, 0.0658, 0.07, 0.08, 0.09, 0.10, 0.11,
             0.12]
    late = [0.0, 0.0, 0.0, 0.0355, 0.0256, 0.0157, 0.0058] + [0.0] * 6
    spans = merged([Stall(0, 0.0205, 0.0655)])
    result = explain_misses([3, 4, 5, 6, 7, 12], ticks, late, spans, wall_period_s=period,
                            latency_p50_s=p50)
    # tick 7's window (0.0658 -> 0.07) lies in the stall's aftermath (45 ms more, to
    # 0.1105: the backlog every held-up process clears); tick 12's (0.11 -> 0.12) has 9.5 ms
    # after it: the bench's
    assert result.by_host == [3, 4, 5, 6, 7]
    assert result.unexplained == [12]
    # a bench whose median round trip exceeds the period misses by itself: no excuse
    slow = explain_misses([3, 4, 5, 6], ticks, late, spans, wall_period_s=period,
                          latency_p50_s=12e-3)
    assert slow.by_host == []
    # the same back-to-back ticks without a stall: the plant itself was late, not the host
    alone = explain_misses([4, 5, 6], ticks, late, [], wall_period_s=period,
                           latency_p50_s=p50)
    assert alone.by_host == []


def test_stall_file_round_trip_ignores_a_torn_line(tmp_path: Path) -> None:
    path = tmp_path / "stalls.txt"
    path.write_text("0 1.5 1.51\n1 2.25 2.5\n0 3.0", encoding="utf-8")
    assert read_stalls(path) == [Stall(0, 1.5, 1.51), Stall(1, 2.25, 2.5)]


def test_the_watcher_runs_at_top_priority_or_says_why_not(tmp_path: Path) -> None:
    out = tmp_path / "stalls-0.txt"
    done = subprocess.run([sys.executable, "-m", "hil.timing.stalls", "--cpu", "0", "--out",
                           str(out), "--duration", "0.3"], capture_output=True, text=True,
                          timeout=60, check=False)
    if done.returncode == 2:  # no SCHED_FIFO here: a clear line, no traceback
        assert "SCHED_FIFO" in done.stderr
        assert "Traceback" not in done.stderr
        assert os.geteuid() != 0
        return
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("cpu 0: "), done.stdout
    for stall in read_stalls(out):  # whatever this machine's host took, well formed
        assert stall.cpu == 0
        assert stall.length_s > 2e-3


def test_a_watcher_whose_parent_is_killed_exits(tmp_path: Path) -> None:
    # the parent: a shell that starts a watcher (no --duration) and is killed outright
    parent = subprocess.Popen(
        ["sh", "-c", f"{sys.executable} -m hil.timing.stalls --cpu 0 --out "
                     f"{tmp_path / 's.txt'} & echo $! ; wait"],
        stdout=subprocess.PIPE, text=True)
    assert parent.stdout is not None
    watcher = int(parent.stdout.readline())
    time.sleep(1.0)
    if os.geteuid() == 0:  # it can watch here: running until its parent goes
        assert "zombie" not in Path(f"/proc/{watcher}/status").read_text()
    parent.kill()
    parent.wait()
    deadline = time.monotonic() + 5.0  # it checks its parent every 256 wake-ups (~0.3 s)
    while time.monotonic() < deadline and Path(f"/proc/{watcher}").exists() \
            and "zombie" not in Path(f"/proc/{watcher}/status").read_text():
        time.sleep(0.05)
    assert not Path(f"/proc/{watcher}").exists() or \
        "zombie" in Path(f"/proc/{watcher}/status").read_text()


def test_a_stall_is_followed_by_an_aftermath_as_long_as_itself() -> None:
    assert with_aftermath([(1.0, 1.1)]) == [(1.0, pytest.approx(1.2))]
    # overlapping aftermaths merge; a short stall's ends sooner
    assert with_aftermath([(1.0, 1.1), (1.15, 1.2), (2.0, 2.001)]) == [
        (1.0, pytest.approx(1.25)), (2.0, pytest.approx(2.002))]


def test_misses_the_fault_schedule_caused_are_its_own_whatever_the_stalls() -> None:
    period, p50 = 10e-3, 1e-3
    ticks = [k * period for k in range(10)]
    late = [0.0] * 10
    spans = merged([Stall(0, 0.0305, 0.0399)])
    result = explain_misses([4, 6, 8], ticks, late, spans, wall_period_s=period,
                            latency_p50_s=p50, scheduled={4, 8})
    assert result.by_schedule == [4, 8]
    assert result.by_host == []
    assert result.unexplained == [6]
