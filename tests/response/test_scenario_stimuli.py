"""Stimuli as part of a scenario: `[[stimuli]]` in a scenario file runs with `hil
simulate`, and bad entries are refused with exit 2."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from tests.response.conftest import ROOT

if TYPE_CHECKING:
    from pathlib import Path

    from tests.hilcli import HilCli

FOC = ROOT / "bench_configs" / "paper_foc.toml"
SINE = """duration = 0.05
seed = 3

[[stimuli]]
point = "theta_ref"
signal = "sine"
amplitude = 0.002
f_min_hz = 50.0
start_s = 0.01
periods = 2
settle_periods = 0
"""


def test_sine_in_a_scenario_file_reaches_the_firmware(hil_cli: HilCli, tmp_path: Path) -> None:
    """The position reference the firmware logged is A sin(2 pi f (t - t0)) inside the
    window (two periods of 50 Hz from 10 ms) and the hold (0) outside it."""
    scenario = tmp_path / "sine.toml"
    scenario.write_text(SINE, encoding="utf-8")
    out = tmp_path / "run"
    done = hil_cli("simulate", str(FOC), "--scenario", str(scenario), "--out", str(out),
                   "--no-progress")
    assert done.returncode == 0, done.stderr
    with np.load(out / "trace.npz") as trace:
        t, ref = trace["t"], trace["theta_ref"]
        theta = trace["theta"]
    inside = (t >= 0.01) & (t < 0.05)
    expected = np.where(inside, 0.002 * np.sin(2 * np.pi * 50.0 * (t - 0.01)), 0.0)
    assert np.max(np.abs(ref - expected)) < 1e-12
    # and the rotor follows it: the FOC's position loop (17 Hz bandwidth) is about -6 dB
    # at 50 Hz; more than a tenth of the amplitude is motion, not encoder noise (0.1 mrad)
    assert np.max(np.abs(theta[inside])) > 0.1 * 0.002
    assert np.max(np.abs(theta[t < 0.01])) < 0.1 * 0.002


def test_unknown_stimulus_key_exits_2(hil_cli: HilCli, tmp_path: Path) -> None:
    scenario = tmp_path / "bad.toml"
    scenario.write_text(SINE.replace("periods = 2", "periods = 2\nfrequency = 3"),
                        encoding="utf-8")
    done = hil_cli("simulate", str(FOC), "--scenario", str(scenario), "--out",
                   str(tmp_path / "o"), "--no-progress")
    assert done.returncode == 2
    assert "stimuli[0]" in done.stderr
    assert "unknown key(s) frequency" in done.stderr


def test_bad_point_exits_2(hil_cli: HilCli, tmp_path: Path) -> None:
    scenario = tmp_path / "bad.toml"
    scenario.write_text(SINE.replace('"theta_ref"', '"torque"'), encoding="utf-8")
    done = hil_cli("simulate", str(FOC), "--scenario", str(scenario), "--out",
                   str(tmp_path / "o"), "--no-progress")
    assert done.returncode == 2
    assert "point must be one of" in done.stderr
