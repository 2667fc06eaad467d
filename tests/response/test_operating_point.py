"""`--offset` sets the operating point (here a speed) and `--settle-periods` the periods
left out before the analysis."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import numpy as np

from tests.response.conftest import ROOT

if TYPE_CHECKING:
    from pathlib import Path

    from tests.hilcli import HilCli

FOC = ROOT / "bench_configs" / "paper_foc.toml"


def test_speed_response_at_an_operating_speed(hil_cli: HilCli, tmp_path: Path) -> None:
    """At 20 rad/s (the offset, from t = 0) a 0.5 rad/s multisine, 4 frequencies 20-200 Hz
    of one 0.05 s period: 2 settling + 2 averaged periods after 20 ms, 0.22 s simulated."""
    out = tmp_path / "at_speed"
    done = hil_cli("response", str(FOC), "--inject", "omega_ref", "--measure", "omega",
                   "--amplitude", "0.5", "--offset", "20", "--f-min", "20", "--f-max", "200",
                   "--points", "4", "--periods", "2", "--settle-periods", "2", "--out",
                   str(out), "--no-progress", "--no-figure")
    assert done.returncode == 0, done.stderr
    run = out / "runs" / "paper_foc"
    with np.load(run / "trace.npz") as trace:
        t, omega, ref = trace["t"], trace["omega"], trace["omega_ref"]
    figures = json.loads((out / "response.json").read_text(encoding="utf-8"))
    (measured,) = figures["runs"]
    assert measured["offset"] == 20.0
    period = 1.0 / 20.0  # the multisine's period: its lowest frequency
    analysed = t >= 0.02 + 2 * period
    assert abs(t[-1] - (0.02 + 4 * period)) < 2e-4
    # the drive runs at the operating speed: the references' mean over the analysed
    # periods is the offset (the multisine's mean over whole periods is zero), and the
    # rotor's is within the speed loop's error of it (no load, friction fed forward)
    assert abs(np.mean(ref[analysed]) - 20.0) < 1e-9
    assert abs(np.mean(omega[analysed]) - 20.0) < 0.05
    assert np.min(omega[analysed]) > 20.0 - 3 * 0.5
    assert "stimulus multisine" not in done.stderr
