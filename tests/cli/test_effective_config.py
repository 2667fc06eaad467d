"""The config travels once: `hil bench` validates the effective config (every override and
the mode applied to the object), serialises it once, and each node process runs with exactly
that object instead of re-reading the TOML and re-applying command-line strings; and each
process loads the DBC once (one :class:`~hil.link.codec.Codec`, siblings share its catalogue).

Each node writes the config it received (``nodes/plant_config.json``,
``nodes/firmware_config.json``) from its own process; the parent writes ``manifest.json``
from its own: the test compares them, and the three outputs that name the mode.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest
from tomltext import set_keys

from hil.cli.common import EFFECTIVE_CONFIG_FILE, load_effective_config, with_mode
from hil.config import BenchConfig, BenchMode
from tests.shipped import config_text

ROOT = Path(__file__).resolve().parents[2]
HIL = [sys.executable, "-m", "hil.cli.main"]
DURATION_S = 0.005
"""200 control periods: 2 s of wall time at the shipped 10 ms real-time period."""


def _lockstep_config(tmp_path: Path) -> Path:
    """The shipped real-time config (actuation delay 1, so real time is allowed) set to
    ``[timing] mode = "lockstep"``: the mode must come from ``--mode``."""
    text = config_text(ROOT / "bench_configs" / "paper_mpc_realtime.toml")
    path = tmp_path / "lockstep_delay1.toml"
    path.write_text(set_keys(text, "timing", {"mode": '"lockstep"'}), encoding="utf-8")
    assert BenchConfig.from_toml(path).timing.mode is BenchMode.LOCKSTEP
    return path


@pytest.mark.timeout(600)
def test_bench_mode_realtime_on_a_lockstep_config_reaches_every_node_and_output(
        tmp_path: Path) -> None:
    config_path = _lockstep_config(tmp_path)
    out = tmp_path / "run"
    proc = subprocess.run([*HIL, "-v", "bench", str(config_path), "--mode", "realtime",
                           "--duration", str(DURATION_S), "--seed", "3", "--out", str(out),
                           "--no-progress", "--no-plots"],
                          capture_output=True, text=True, timeout=500, check=False, cwd=ROOT)
    # 1 is a timing check (deadline misses on a loaded machine): not what this test is about
    assert proc.returncode in (0, 1), proc.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    timing = json.loads((out / "timing.json").read_text())
    metrics = json.loads((out / "metrics.json").read_text())
    assert manifest["config"]["timing"]["mode"] == "realtime"
    assert timing["mode"] == "realtime"
    assert metrics["mode"] == "realtime"
    assert metrics["steps"] == round(DURATION_S / 25e-6)  # --duration reached the nodes
    # each node ran with the parent's effective config, the mode and the overrides included
    for role in ("plant", "firmware"):
        node = json.loads((out / "nodes" / f"{role}_config.json").read_text())
        assert node["mode"] == "realtime"
        assert node["config"] == manifest["config"], role
    # the object the nodes read is the one an independent load with the same overrides gives
    expected = with_mode(BenchConfig.from_toml(config_path).with_duration(DURATION_S)
                         .with_seed(3), BenchMode.REALTIME)
    # ... and the E2E key the parent drew for this run (per_run), the manifest's
    assert expected.bus.e2e_key is None
    assert isinstance(manifest["e2e_key"], int)
    expected = dataclasses.replace(expected, bus=dataclasses.replace(
        expected.bus, e2e_key=manifest["e2e_key"]))
    assert load_effective_config(out / "nodes" / EFFECTIVE_CONFIG_FILE) == expected
    # one Codec per process: each loaded and compiled the DBC once (its catalogue's log
    # line, -v), the parent (bus monitor, offline twin, checks) and both nodes
    loaded = "hil.link.catalogue: DBC "
    assert proc.stderr.count(loaded) == 1, proc.stderr
    for role in ("plant", "firmware"):
        log = (out / "nodes" / f"{role}.log").read_text(encoding="utf-8")
        assert log.count(loaded) == 1, (role, log)


def test_a_node_refuses_an_unreadable_effective_config(tmp_path: Path) -> None:
    bad = tmp_path / "effective_config.pickle"
    bad.write_bytes(b"not a pickle")
    proc = subprocess.run([*HIL, "plant", str(ROOT / "bench_configs" / "paper_foc.toml"),
                           "--out", str(tmp_path / "p"), "--effective-config", str(bad)],
                          capture_output=True, text=True, timeout=120, check=False, cwd=ROOT)
    assert proc.returncode == 2, proc.stderr
    assert "--effective-config" in proc.stderr
