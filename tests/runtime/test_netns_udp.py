"""The bench over python-can's udp_multicast inside a private network namespace.

udp_multicast never runs in the main namespace here (its packets would leave on eth0):
each test runs ``hil`` under ``unshare -n`` with only the loopback up and multicast routed
on it (:mod:`tests.netns`). Skipped where a network namespace cannot be made (not root, no
user namespaces).
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import numpy as np
import pytest
from twins import assert_columns_equal, offline_trace

from hil.config import BenchConfig
from hil.timing import hops
from tests.netns import needs_netns, run_hil_in_netns

if TYPE_CHECKING:
    from pathlib import Path

GROUP = "239.74.163.2"
BUS = ("-i", "udp_multicast", "-c", GROUP)

pytestmark = needs_netns


@pytest.mark.timeout(600)
def test_lockstep_over_udp_multicast_equals_offline(short_config, tmp_path: Path) -> None:
    path = short_config("paper_mpc_position_designed", duration=0.01, load_at=0.006)
    out = tmp_path / "bench"
    # udp_multicast is physical to the arming interlock: without --arm nothing energises
    refused = run_hil_in_netns("bench", str(path), "--out", str(tmp_path / "refused"),
                            "--no-progress", "--no-plots", *BUS)
    assert refused.returncode == 2, refused.stderr
    assert "--arm" in refused.stderr
    proc = run_hil_in_netns("bench", str(path), "--out", str(out), "--no-progress", "--no-plots",
                         *BUS, "--arm")
    assert proc.returncode == 0, proc.stderr
    assert "udp_multicast" in proc.stdout + proc.stderr
    config = BenchConfig.from_toml(path)
    twin = offline_trace(config)
    with np.load(out / "trace.npz") as trace:
        assert sorted(trace.files) == sorted(twin)
        assert_columns_equal(trace, twin)


@pytest.mark.timeout(600)
def test_realtime_over_udp_multicast_with_hop_budget(short_config, tmp_path: Path) -> None:
    # a 10 ms wall period (time scale 400): far above this link's echo p99 even on a loaded
    # 2-core machine, so the run itself is not what is tested, its accounting is
    path = short_config("paper_mpc_realtime", duration=0.01, load_at=0.006)
    out = tmp_path / "rt"
    proc = run_hil_in_netns("bench", str(path), "--mode", "realtime", "--time-scale", "400",
                         "--out", str(out), "--no-progress", "--no-plots", *BUS, "--arm")
    timing = json.loads((out / "timing.json").read_text())
    assert timing["mode"] == "realtime", proc.stderr
    steps = BenchConfig.from_toml(path).steps
    assert timing["cycles"] == steps
    assert timing["frames_lost"] == 0
    assert timing["frames_corrupt"] == 0
    metrics = json.loads((out / "metrics.json").read_text())
    # bus.frames counts what the monitor saw on the multicast group: every measurement
    assert metrics["bus"]["frames"]["Measurement"] == steps

    nodes = out / "nodes"
    table = hops.hop_table(hops.load(nodes / hops.PLANT_HOPS),
                           hops.load(nodes / hops.FIRMWARE_HOPS))
    latency = np.fromfile(nodes / "plant_latency_us.f64")
    # every answered cycle is in the table, and its hops add up to the latency the plant
    # measured on its own (float rounding of µs-sized differences of ~1e4 s clocks: 1e-6 µs)
    assert table["latency"].size == latency.size > 0.9 * steps
    np.testing.assert_allclose(np.sort(table["latency"]), np.sort(latency), atol=1e-6)
    total = sum(table[name] for name in hops.HOPS)
    np.testing.assert_allclose(total, table["latency"], atol=1e-3)
    # the kernel stamps a udp frame at the receiving socket: a physical instant between the
    # sender's tick and the receiver's pick-up
    assert np.all(table["fw_pickup"] >= 0.0)
    assert np.all(table["plant_pickup"] >= 0.0)
    assert np.all(table["fw_step"] > 0.0)


@pytest.mark.timeout(300)
def test_probe_over_udp_multicast_loses_no_ping(tmp_path: Path) -> None:
    # a node hears its own frames on udp_multicast: the prober must wait for the echo
    # node's heartbeat, not its own, or the first pings go out before the echo listens
    out = tmp_path / "probe.json"
    proc = run_hil_in_netns("probe", "--count", "200", "--out", str(out), *BUS, "--arm")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    result = json.loads(out.read_text())
    assert result["lost"] == 0
    assert result["interface"] == "udp_multicast"
    assert sum(result["histogram_us"]["counts"]) == 200
