"""Time-scale suggestion from echo round trips (hil.timing.suggest, hil probe --suggest)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hil.timing.suggest import suggest_time_scale

ROOT = Path(__file__).resolve().parents[2]
REALTIME = ROOT / "bench_configs" / "paper_mpc_realtime.toml"


def test_deadline_quantile_sets_the_period_when_the_tail_is_rare() -> None:
    # 0.5 % of round trips at 2 ms: more than the 0.1 % miss budget, so the 99.9 %
    # quantile (2 ms) decides the period, while the p99 (200 µs) would allow 400 µs.
    rtt = np.r_[np.full(995, 200.0), np.full(5, 2000.0)]
    s = suggest_time_scale(rtt, control_period=25e-6, max_deadline_miss_ratio=0.001,
                           max_latency_p99_period_ratio=0.5, overhead=1.0, margin=1.0)
    assert s.limiting == "deadline misses"
    assert s.min_period_us == pytest.approx(2000.0)
    assert s.time_scale == 80.0  # 2000 µs / 25 µs


def test_latency_ratio_sets_the_period_for_a_heavy_tail() -> None:
    rtt = np.r_[np.full(900, 200.0), np.full(100, 1000.0)]  # p99 = 1000 µs
    s = suggest_time_scale(rtt, control_period=25e-6, max_deadline_miss_ratio=0.001,
                           max_latency_p99_period_ratio=0.25, overhead=1.0, margin=1.5)
    assert s.limiting == "latency p99"
    assert s.min_period_us == pytest.approx(4000.0)
    assert s.time_scale == 240.0  # 4000 / 25 x 1.5, a multiple of 4
    assert s.feasible


def test_absolute_p99_limit_reported_infeasible() -> None:
    s = suggest_time_scale(np.full(200, 900.0), control_period=25e-6,
                           max_latency_p99_us=500.0, overhead=1.0)
    assert not s.feasible


def test_too_few_samples_refused() -> None:
    with pytest.raises(ValueError, match="at least 100"):
        suggest_time_scale([100.0] * 10, control_period=25e-6)


def _hil(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hil.cli.main", *args], capture_output=True,
                          text=True, timeout=240, check=False)


@pytest.mark.timeout(300)
def test_probe_suggest_end_to_end(tmp_path: Path, fresh_hub: str) -> None:
    out = tmp_path / "probe.json"
    proc = _hil("probe", str(REALTIME), "--suggest", "--count", "200", "--interval-us", "2000",
                "-i", "remote", "-c", fresh_hub, "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    result = json.loads(out.read_text())
    s = result["suggestion"]
    rtt = result["rtt_us"]
    # the p99 rule applied to the measured p99 (x1.5 overhead, ratio 0.5 in the config)
    assert s["needs_us"]["latency p99"] == pytest.approx(rtt["p99"] * 1.5 / 0.5, rel=1e-9)
    assert s["time_scale"] >= s["min_period_us"] / 25.0 * 1.5
    assert "suggested time_scale" in proc.stderr


def test_probe_suggest_needs_a_config() -> None:
    proc = _hil("probe", "--suggest")
    assert proc.returncode == 2
    assert "needs CONFIG" in proc.stderr
    assert "Traceback" not in proc.stderr
