"""The FOC current loop measured through `hil response` against its analytic
discrete-time model, and the speed loop's crossover against the design `--explain`
prints."""

from __future__ import annotations

import csv
import json
import re
from typing import TYPE_CHECKING

import numpy as np

from hil.config import BenchConfig
from hil.stimuli.model import current_loop
from tests.response.conftest import DATA, ROOT

if TYPE_CHECKING:
    from pathlib import Path

    from tests.hilcli import HilCli

FOC = ROOT / "bench_configs" / "paper_foc.toml"


def _csv(path: Path) -> dict[str, np.ndarray]:
    with path.open(encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    return {key: np.array([float(r[key]) for r in rows]) for key in rows[0]}


def test_current_loop_matches_the_discrete_model(hil_cli: HilCli, tmp_path: Path) -> None:
    """10 Hz .. PWM/10 = 1 kHz: within 0.5 dB and 5 deg of T_i(z), coherence >= 0.95.

    The model (hil.stimuli.model.current_loop) is the winding under the zero-order-held
    mean PWM voltage with the shipped PI and resistive-drop feed-forward; the plant
    switches at exact instants, adds sensor noise (0.05 A) and 1/32 A ADC steps and the
    firmware closes the loop on its EKF's current. 12 frequencies, 3 averaged periods of
    0.1 s after one settling period: 0.42 s simulated.
    """
    config = DATA / "foc_current_loop.toml"
    out = tmp_path / "current"
    done = hil_cli("response", str(config), "--inject", "i_q_ref", "--measure", "i_q",
                   "--amplitude", "3", "--f-min", "10", "--f-max", "1000", "--points", "12",
                   "--periods", "3", "--out", str(out), "--no-progress", "--no-figure")
    assert done.returncode == 0, done.stderr
    data = _csv(out / "response.csv")
    f = data["frequency_hz"]
    assert f[0] == 10.0
    assert f[-1] == 1000.0
    assert len(f) == 12
    model = current_loop(BenchConfig.from_toml(config).firmware, f)
    gain_err = data["i_q_gain_db"] - 20 * np.log10(np.abs(model))
    phase_err = data["i_q_phase_deg"] - np.degrees(np.unwrap(np.angle(model)))
    assert np.max(np.abs(gain_err)) <= 0.5, gain_err
    assert np.max(np.abs(phase_err)) <= 5.0, phase_err
    assert np.min(data["i_q_coherence"]) >= 0.95, data["i_q_coherence"]
    figures = json.loads((out / "response.json").read_text(encoding="utf-8"))
    assert figures["point"] == "i_q_ref"
    assert figures["runs"][0]["controller"] == "foc"
    # the closed current loop peaks a little (technical optimum) and is still above
    # -3 dB at 1 kHz: its -3 dB point lies beyond the measured range
    assert figures["bandwidth_hz"] is None
    assert figures["peak_gain_db"] < 1.0


def test_speed_loop_crossover_within_ten_percent(hil_cli: HilCli, tmp_path: Path) -> None:
    """The shipped FOC's speed loop opened by an i_q_ref injection crosses over within
    10 % of the crossover `hil simulate --explain` prints for these gains."""
    explained = hil_cli("simulate", str(FOC), "--explain", "--duration", "0.01", "--out",
                        str(tmp_path / "explain"), "--no-progress")
    assert explained.returncode == 0, explained.stderr
    found = re.search(r"([0-9.]+) Hz with these gains around the discrete current loop",
                      explained.stdout)
    assert found is not None, explained.stdout
    designed = float(found.group(1))
    out = tmp_path / "speed"
    done = hil_cli("response", str(FOC), "--inject", "i_q_ref", "--measure", "omega",
                   "--amplitude", "4", "--f-min", "40", "--f-max", "600", "--points", "14",
                   "--periods", "3", "--out", str(out), "--no-progress", "--no-figure")
    assert done.returncode == 0, done.stderr
    figures = json.loads((out / "response.json").read_text(encoding="utf-8"))
    measured = figures["gain_crossover_hz"]
    assert measured is not None
    assert abs(measured - designed) <= 0.10 * designed, (measured, designed)
    assert figures["phase_margin_deg"] > 30.0
    assert "loop crossover" in done.stdout
