"""The per-hop latency budget of a real-time run over the embedded hub.

A firmware made slow by ``[timing] extra_compute_delay_us`` must show its delay in the
firmware's step hop, and every cycle's hops must add up to the latency the plant measured
on its own. What is asserted is the accounting, never how fast this machine is.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from tomltext import set_keys

from hil.timing import hops

ROOT = Path(__file__).resolve().parents[2]
HIL = [sys.executable, "-m", "hil.cli.main"]
DELAY_US = 3000.0


def test_counters_unwrap_across_the_8_bit_wrap() -> None:
    counters = np.array([254, 255, 0, 1, 3], dtype=np.float64)  # 2 lost before the last
    assert hops._unwrap(counters).tolist() == [254, 255, 256, 257, 259]


@pytest.mark.timeout(300)
def test_slow_firmware_shows_in_the_step_hop(tmp_path: Path) -> None:
    text = (ROOT / "bench_configs" / "paper_mpc_realtime.toml").read_text(encoding="utf-8")
    text = set_keys(text, "timing",
                    {"extra_compute_delay_us": str(DELAY_US), "watchdog_ticks": "100000"})
    # the config names its scenario file relative to itself
    shutil.copytree(ROOT / "bench_configs" / "scenarios", tmp_path / "scenarios")
    path = tmp_path / "slow.toml"
    path.write_text(text, encoding="utf-8")
    out = tmp_path / "out"
    # 400 x 25 µs = a 10 ms wall period: the 3 ms step fits, nothing is lost
    proc = subprocess.run([*HIL, "bench", str(path), "--mode", "realtime", "--time-scale",
                           "400", "--duration", "0.005", "--out", str(out), "--no-progress",
                           "--no-plots"],
                          capture_output=True, text=True, timeout=240, check=False)
    nodes = out / "nodes"
    assert (nodes / hops.PLANT_HOPS).exists(), proc.stderr
    table = hops.hop_table(hops.load(nodes / hops.PLANT_HOPS),
                           hops.load(nodes / hops.FIRMWARE_HOPS))
    latency = np.fromfile(nodes / "plant_latency_us.f64")
    assert table["latency"].size == latency.size > 100
    np.testing.assert_allclose(np.sort(table["latency"]), np.sort(latency), atol=1e-6)
    # the hops telescope: float rounding of differences of ~1e4 s clocks is ~1e-6 µs each
    np.testing.assert_allclose(sum(table[name] for name in hops.HOPS), table["latency"],
                               atol=1e-3)
    # the emulated compute is a busy wait of at least DELAY_US inside the step
    assert table["fw_step"].min() >= DELAY_US
    budget = hops.hop_budget(table)
    assert budget["cycles"] == latency.size
    medians = {name: budget["hops"][name]["p50_us"] for name in hops.HOPS}
    assert max(medians, key=lambda name: medians[name]) == "fw_step"
    # over the slowest 1 %, the hop means add up to the mean tail latency
    tail = sum(budget["hops"][name]["tail_mean_us"] for name in hops.HOPS)
    assert tail == pytest.approx(budget["hops"]["latency"]["tail_mean_us"], abs=1e-3)
    lines = hops.format_budget(budget)
    assert len(lines) == 2 + 1 + len(hops.HOPS) + 1
    assert "firmware: controller step" in "\n".join(lines)
