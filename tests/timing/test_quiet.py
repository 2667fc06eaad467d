"""The quiet-machine gate of the real-time benchmarks (issue 30): it reads the kernel's
per-CPU jiffies right, and on a machine made busy on purpose (one spinning process per
CPU, so the CPUs are ~0 % idle whatever else runs) the gate and a real benchmark refuse
with ``machine busy: rerun`` and exit 3 instead of printing a figure."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from hil.timing.quiet import BUSY_EXIT, MAX_WAIT_ENV, idle_shares, parse_proc_stat

if TYPE_CHECKING:
    from collections.abc import Iterator

ROOT = Path(__file__).resolve().parents[2]

# /proc/stat as the kernel writes it (proc(5)): the aggregate line, then one line per CPU
STAT_BEFORE = """cpu  23646 0 4696 38387 394 0 189 504 0 0
cpu0 9740 0 1913 21892 47 0 66 254 0 0
cpu1 13906 0 2783 16494 346 0 122 250 0 0
intr 275099 0 0 0
ctxt 441023
"""
# 5 s later at 100 Hz: cpu0 idle 470 + iowait 10 of 500 jiffies, cpu1 busy 400 of 500
# (steal 20 of them: a CPU the hypervisor took away is not idle)
STAT_AFTER = """cpu  24246 0 4796 38907 404 0 189 524 0 0
cpu0 9750 0 1923 22362 57 0 66 254 0 0
cpu1 14246 0 2873 16544 346 0 122 270 0 0
intr 275999 0 0 0
"""


def test_proc_stat_is_read_as_idle_plus_iowait_of_all_jiffies() -> None:
    before = parse_proc_stat(STAT_BEFORE)
    assert before == {0: (21892 + 47, 9740 + 1913 + 21892 + 47 + 66 + 254),
                      1: (16494 + 346, 13906 + 2783 + 16494 + 346 + 122 + 250)}
    shares = idle_shares(before, parse_proc_stat(STAT_AFTER), [0, 1, 2])
    assert shares[0] == pytest.approx(480 / 500)
    assert shares[1] == pytest.approx(50 / 500)
    assert shares[2] == 0.0  # a CPU not in /proc/stat counts as busy, never as idle


def test_the_live_proc_stat_has_every_cpu_this_process_may_use() -> None:
    times = parse_proc_stat(Path("/proc/stat").read_text(encoding="ascii"))
    assert set(os.sched_getaffinity(0)) <= set(times)
    assert all(0 <= idle <= total for idle, total in times.values())


@pytest.fixture
def busy_machine() -> Iterator[None]:
    """One spinning process pinned to each CPU of this process's affinity."""
    burners = [subprocess.Popen([sys.executable, "-c",
                                 f"import os; os.sched_setaffinity(0, {{{cpu}}})\n"
                                 "while True: pass"])
               for cpu in sorted(os.sched_getaffinity(0))]
    try:
        yield
    finally:
        for proc in burners:
            proc.kill()
            proc.wait()


def _gate_env(max_wait_s: str) -> dict[str, str]:
    return {**os.environ, MAX_WAIT_ENV: max_wait_s}


@pytest.mark.timeout(120)
@pytest.mark.usefixtures("busy_machine")
def test_the_gate_refuses_a_busy_machine_with_exit_3() -> None:
    proc = subprocess.run([sys.executable, "-m", "hil.timing.quiet", "--max-wait", "0"],
                          capture_output=True, text=True, timeout=100, check=False)
    assert proc.returncode == BUSY_EXIT, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("before: load average ")
    assert "quiet-machine check: idle over the last 5 s cpu" in lines[1]
    assert lines[-1].startswith("machine busy: rerun (after: load average ")
    assert "machine quiet" not in proc.stdout


@pytest.mark.timeout(120)
@pytest.mark.usefixtures("busy_machine")
def test_a_realtime_benchmark_prints_no_figure_on_a_busy_machine() -> None:
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_realtime.py"),
                           "--scales", "400", "--duration", "0.001", "--probe-count", "10"],
                          capture_output=True, text=True, timeout=100, check=False,
                          env=_gate_env("0"))
    assert proc.returncode == BUSY_EXIT, proc.stdout + proc.stderr
    assert "machine busy: rerun" in proc.stdout
    # nothing measured: no echo round trip, no table, no verdict
    assert "echo round trip" not in proc.stdout
    assert "smallest passing" not in proc.stdout


def test_a_bad_wait_in_the_environment_is_refused_with_exit_2() -> None:
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_pacer.py")],
                          capture_output=True, text=True, timeout=60, check=False,
                          env=_gate_env("soon"))
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert f"{MAX_WAIT_ENV}='soon'" in proc.stderr


def test_the_gate_cli_refuses_a_negative_wait_with_exit_2() -> None:
    proc = subprocess.run([sys.executable, "-m", "hil.timing.quiet", "--max-wait", "-1"],
                          capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 2
    assert "--max-wait must be 0..3600 s" in proc.stderr
