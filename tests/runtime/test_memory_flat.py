"""Memory does not grow with the run length (the short pair of benchmarks/bench_memory.py).

Before the records were streamed, every step cost the bench ~2.7 KiB that stayed until the
end (80 000 lockstep steps took it from 175 to 389 MiB) and the offline run preallocated its
whole record: 10x more steps then meant tens of MiB more. Streamed, the peaks of a run and
of a 10x longer one differ by the noise of the allocator and of page-cache reads."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HIL = [sys.executable, "-m", "hil.cli.main"]
GROWTH_LIMIT = 0.10
"""The issue's bound: a 10x longer run's peak RSS within 10 % of the shorter's."""


def _simulate_peak_mib(config: Path, duration: float, out: Path) -> float:
    # a fresh interpreter per run, so RUSAGE_CHILDREN is this run's peak alone
    code = ("import resource, subprocess, sys; "
            "p = subprocess.run(sys.argv[1:], capture_output=True); "
            "assert p.returncode == 0, p.stderr; "
            "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0)")
    done = subprocess.run(
        [sys.executable, "-c", code, *HIL, "simulate", str(config), "--duration", str(duration),
         "--out", str(out), "--no-progress"],
        capture_output=True, text=True, timeout=600, check=True, cwd=ROOT)
    return float(done.stdout)


@pytest.mark.timeout(900)
def test_offline_peak_rss_is_flat_in_the_duration(tmp_path: Path) -> None:
    config = ROOT / "bench_configs" / "paper_mpc_position_designed.toml"
    # first a tiny run: a kernel compiled (not loaded from numba's cache) costs ~90 MiB once
    _simulate_peak_mib(config, 0.001, tmp_path / "warm")
    short = _simulate_peak_mib(config, 0.5, tmp_path / "short")   # 20 000 steps
    long = _simulate_peak_mib(config, 5.0, tmp_path / "long")     # 200 000 steps
    assert long <= short * (1.0 + GROWTH_LIMIT), (short, long)
    with (tmp_path / "long" / "metrics.json").open() as handle:
        assert json.load(handle)["steps"] == 200_000


@pytest.mark.timeout(900)
def test_lockstep_bench_peak_rss_is_flat_in_the_duration(tmp_path: Path) -> None:
    config = ROOT / "bench_configs" / "paper_mpc_position_designed.toml"
    peaks = {}
    for name, duration in (("short", 0.05), ("long", 0.5)):   # 2 000 and 20 000 steps
        out = tmp_path / name
        done = subprocess.run(
            [*HIL, "bench", str(config), "--mode", "lockstep", "--duration", str(duration),
             "--out", str(out), "--no-progress"],
            capture_output=True, text=True, timeout=800, check=False, cwd=ROOT)
        assert done.returncode == 0, done.stderr
        peaks[name] = json.loads((out / "timing.json").read_text())["peak_rss_mib"]
    for proc in ("bench", "plant", "firmware"):
        assert peaks["long"][proc] <= peaks["short"][proc] * (1.0 + GROWTH_LIMIT), (proc, peaks)
