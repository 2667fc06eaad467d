"""A load-torque stimulus (the plant's load profile) measures the dynamic compliance:
at 1 kHz, far above the FOC's speed loop, the speed answers the torque like the bare
inertia, omega / T_l = 1 / (j w J)."""

from __future__ import annotations

import csv
import math
from typing import TYPE_CHECKING

from hil.config import BenchConfig
from tests.response.conftest import ROOT

if TYPE_CHECKING:
    from pathlib import Path

    from tests.hilcli import HilCli

FOC = ROOT / "bench_configs" / "paper_foc.toml"


def test_compliance_is_the_inertia_far_above_the_speed_loop(hil_cli: HilCli,
                                                            tmp_path: Path) -> None:
    """0.5 N*m at 1 kHz, 8 averaged periods (0.03 s simulated).

    Tolerance 1.5 dB: the speed loop's ``|1 / (1 + L)|`` at 1 kHz is +1.0 dB by the model
    (``hil.stimuli.model.speed_open_loop``: |L| = -19 dB near its -180 deg phase), the
    load table's linear interpolation between control periods -0.3 dB; phase 90 deg
    +- 15 deg (the loop moves the phase by at most asin(0.11) = 6.5 deg at |L| = -19 dB;
    linear interpolation is symmetric about the samples, so it adds no phase).
    """
    out = tmp_path / "compliance"
    done = hil_cli("response", str(FOC), "--inject", "t_load", "--measure", "omega",
                   "--amplitude", "0.5", "--signal", "sine", "--f-min", "1000",
                   "--periods", "8", "--out", str(out), "--no-progress", "--no-figure")
    assert done.returncode == 0, done.stderr
    with (out / "response.csv").open(encoding="utf-8") as handle:
        (row,) = list(csv.DictReader(handle))
    f = float(row["frequency_hz"])
    assert f == 1000.0
    j = BenchConfig.from_toml(FOC).motor.j_rotor
    rigid_db = 20 * math.log10(1 / (j * 2 * math.pi * f))
    assert abs(float(row["omega_gain_db"]) - rigid_db) <= 1.5
    assert abs(float(row["omega_phase_deg"]) - 90.0) <= 15.0
    assert float(row["omega_coherence"]) >= 0.9
