"""A lockstep measurement (plant and firmware processes on the embedded hub, the real DBC)
equals its offline twin bit for bit: the response files are byte-identical."""

from __future__ import annotations

from typing import TYPE_CHECKING

import pytest

from tests.response.conftest import ROOT

if TYPE_CHECKING:
    from pathlib import Path

    from tests.hilcli import HilCli

FOC = ROOT / "bench_configs" / "paper_foc.toml"
ARGS = ("--inject", "i_q_ref", "--measure", "i_q,omega,omega_hat", "--amplitude", "2",
        "--f-min", "100", "--f-max", "1000", "--points", "6", "--periods", "2",
        "--start", "0.005", "--no-figure", "--no-progress")


@pytest.mark.slow
def test_lockstep_response_equals_offline(hil_cli: HilCli, tmp_path: Path) -> None:
    """0.065 s simulated (650 PWM periods) over the bus and offline."""
    offline, lockstep = tmp_path / "offline", tmp_path / "lockstep"
    done = hil_cli("response", str(FOC), *ARGS, "--out", str(offline))
    assert done.returncode == 0, done.stderr
    done = hil_cli("response", str(FOC), *ARGS, "--mode", "lockstep", "--out", str(lockstep))
    assert done.returncode == 0, done.stderr
    assert (lockstep / "runs" / "paper_foc" / "timing.json").exists()  # it ran on the bus
    for name in ("response.csv", "response.json"):
        assert (lockstep / name).read_bytes() == (offline / name).read_bytes(), name
