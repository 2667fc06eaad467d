"""Chirps (repeated sweeps, analysed in log-spaced bands) measure the same current loop
as the multisine: within 0.5 dB and 5 deg of the discrete model, 50 Hz-1 kHz."""

from __future__ import annotations

import csv
from typing import TYPE_CHECKING

import numpy as np
import pytest

from hil.config import BenchConfig
from hil.stimuli.model import current_loop
from tests.response.conftest import DATA

if TYPE_CHECKING:
    from pathlib import Path

    from tests.hilcli import HilCli


@pytest.mark.parametrize("signal", ["chirp", "logchirp"])
def test_chirp_current_loop_matches_the_model(hil_cli: HilCli, tmp_path: Path,
                                              signal: str) -> None:
    """A sweep of 10 / f_min = 0.2 s, 1 settling and 2 averaged: 0.62 s simulated. Each
    band's estimate is its bins' summed spectra; the model is taken at the band's
    geometric-mean frequency (its curvature over a band of x1.45 is far below 0.1 dB)."""
    config = DATA / "foc_current_loop.toml"
    out = tmp_path / signal
    done = hil_cli("response", str(config), "--inject", "i_q_ref", "--measure", "i_q",
                   "--amplitude", "2", "--signal", signal, "--f-min", "50", "--f-max", "1000",
                   "--points", "8", "--periods", "2", "--out", str(out), "--no-progress",
                   "--no-figure")
    assert done.returncode == 0, done.stderr
    with (out / "response.csv").open(encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 8
    f = np.array([float(r["frequency_hz"]) for r in rows])
    assert 50.0 <= f[0] < f[-1] <= 1000.0
    model = current_loop(BenchConfig.from_toml(config).firmware, f)
    gain = np.array([float(r["i_q_gain_db"]) for r in rows])
    phase = np.array([float(r["i_q_phase_deg"]) for r in rows])
    coherence = np.array([float(r["i_q_coherence"]) for r in rows])
    assert np.max(np.abs(gain - 20 * np.log10(np.abs(model)))) <= 0.5
    assert np.max(np.abs(phase - np.degrees(np.unwrap(np.angle(model))))) <= 5.0
    assert np.min(coherence) >= 0.95
