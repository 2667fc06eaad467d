"""The real-time benchmarks' options (issue 30): bad input is a usage error (exit 2) before
anything is measured, and ``bench_realtime.py --set`` gives ``hil bench`` the shipped config
with that one ``[timing]`` key changed (the scenario file still found). No timing here: the
figures themselves are taken by the benchmarks alone on a quiet machine."""

from __future__ import annotations

import dataclasses
import importlib.util
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from hil.config import BenchConfig

if TYPE_CHECKING:
    from types import ModuleType

ROOT = Path(__file__).resolve().parents[2]
BENCH = ROOT / "benchmarks"
SHIPPED = ROOT / "bench_configs" / "paper_mpc_realtime.toml"
# usage errors and a derived config: the benchmarks run nothing in real time here
pytestmark = pytest.mark.not_real_time


def _module(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(("script", "args", "says"), [
    ("bench_realtime", ["--runs", "0"], "--runs must be >= 1"),
    ("bench_realtime", ["--scales", "0"], "--scales must be > 0"),
    ("bench_realtime", ["--config", "no/such.toml"], "no such file"),
    ("bench_realtime", ["--rt-priority", "100"], "--rt-priority must be 0..99"),
    ("bench_realtime", ["--set", "spin_us"], "expected KEY=VALUE"),
    ("bench_realtime", ["--set", "spin_us=fast"], "VALUE in TOML"),
    ("bench_pacer", ["--ticks", "0"], "must be > 0"),
    ("bench_soak", ["--minutes", "0"], "--minutes must be > 0"),
    ("bench_soak", ["--rt-priority", "-1"], "--rt-priority must be 0..99"),
])
def test_bad_benchmark_option_is_a_usage_error(script: str, args: list[str], says: str) -> None:
    proc = subprocess.run([sys.executable, str(BENCH / f"{script}.py"), *args],
                          capture_output=True, text=True, timeout=60, check=False, cwd=ROOT)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert says in proc.stderr
    assert "Traceback" not in proc.stderr
    assert "quiet-machine check" not in proc.stdout  # refused before the gate


def test_set_overrides_one_timing_key_of_the_config(tmp_path: Path) -> None:
    bench = _module("bench_realtime")
    overrides = bench.parse_sets(['cpu_placement="none"', "spin_us=650"])
    path = bench.derived_config(SHIPPED, overrides, tmp_path, "derived")
    derived = BenchConfig.from_toml(path)
    shipped = BenchConfig.from_toml(SHIPPED)
    assert derived.timing.cpu_placement == "none"
    assert derived.timing.spin_us == 650.0
    assert derived.scenario == shipped.scenario  # the paper cycle, found from elsewhere
    assert dataclasses.replace(derived, path=shipped.path, name=shipped.name,
                               timing=dataclasses.replace(derived.timing,
                                                          cpu_placement="auto",
                                                          spin_us=300.0)) == shipped
