"""The shipped 700 µs real-time config is paper_mpc_realtime.toml with two keys changed.

Issue 30: at 700 µs (time_scale 28, what a 1 Mbit/s CAN bus allows) with an actuation delay
of one period the command must only beat the next tick, so the latency bound is 0.8 of the
period instead of 0.5; every other key (motor, controller, the other thresholds, the
real-time hygiene) stays the shipped config's, so a pass at 700 µs is the same bench.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import pytest

from hil.config import BenchConfig, BenchMode

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "bench_configs" / "paper_mpc_realtime.toml"
AT_700US = ROOT / "bench_configs" / "paper_mpc_realtime_700us.toml"


def _differences(a: dict[str, object], b: dict[str, object], prefix: str = "") -> set[str]:
    out: set[str] = set()
    for key in a.keys() | b.keys():
        va, vb = a.get(key), b.get(key)
        if isinstance(va, dict) and isinstance(vb, dict):
            out |= _differences(va, vb, f"{prefix}{key}.")
        elif va != vb:
            out.add(f"{prefix}{key}")
    return out


def test_700us_config_differs_only_in_scale_and_latency_ratio() -> None:
    shipped = tomllib.loads(SHIPPED.read_text(encoding="utf-8"))
    fast = tomllib.loads(AT_700US.read_text(encoding="utf-8"))
    assert _differences(shipped, fast) == {"timing.time_scale",
                                           "timing.max_latency_p99_period_ratio"}
    assert fast["timing"]["time_scale"] == 28.0
    assert fast["timing"]["max_latency_p99_period_ratio"] == 0.8


def test_700us_config_loads_as_the_shipped_one_with_those_two_values() -> None:
    shipped = BenchConfig.from_toml(SHIPPED)
    fast = BenchConfig.from_toml(AT_700US)
    assert fast.timing.mode is BenchMode.REALTIME
    assert fast.control_period * fast.timing.time_scale == pytest.approx(700e-6)
    expected = dataclasses.replace(shipped, path=fast.path, name=fast.name,
                                   timing=dataclasses.replace(
                                       shipped.timing, time_scale=28.0,
                                       max_latency_p99_period_ratio=0.8))
    assert fast == expected
