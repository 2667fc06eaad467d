"""A stimulus beyond the limits is refused before it runs; one that reaches i_max anyway
is stopped."""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

from hil.config import BenchConfig
from hil.response import limits
from hil.stimuli.stimulus import Stimulus, plan
from tests.response.conftest import DATA, ROOT

if TYPE_CHECKING:
    from pathlib import Path

    from tests.hilcli import HilCli

MPC = ROOT / "bench_configs" / "paper_mpc_position_designed.toml"


def test_position_stimulus_beyond_i_max_is_refused(hil_cli: HilCli, tmp_path: Path) -> None:
    """0.05 rad at up to 500 Hz needs J w^2 A / k_t of thousands of amperes: exit 2, naming
    i_max and the largest amplitude allowed, which itself passes the check."""
    out = tmp_path / "r"
    done = hil_cli("response", str(MPC), "--inject", "theta_ref", "--measure", "theta",
                   "--amplitude", "0.05", "--f-max", "500", "--out", str(out), "--no-progress")
    assert done.returncode == 2
    assert "i_max = 40 A" in done.stderr
    found = re.search(r"largest amplitude allowed is ([0-9.e+-]+) rad", done.stderr)
    assert found is not None, done.stderr
    allowed = float(found.group(1))
    assert 0.0 < allowed < 0.05
    config = BenchConfig.from_toml(MPC)
    stim = Stimulus(point="theta_ref", amplitude=allowed * 0.999, f_max_hz=500.0)
    assert limits.check(config, plan(stim, config.control_period)) is None
    assert not (out / "response.csv").exists()


def test_voltage_limit_names_itself(hil_cli: HilCli, tmp_path: Path) -> None:
    """30 V into u_q exceeds u_dc / sqrt(3) = 27.7 V."""
    done = hil_cli("response", str(ROOT / "bench_configs" / "paper_foc.toml"), "--inject",
                   "u_q", "--amplitude", "30", "--signal", "sine", "--f-min", "100",
                   "--out", str(tmp_path / "v"), "--no-progress")
    assert done.returncode == 2
    assert "voltage limit u_dc/sqrt(3) = 27.7 V" in done.stderr
    assert "largest amplitude allowed is" in done.stderr


def test_current_point_needs_a_current_loop(hil_cli: HilCli, tmp_path: Path) -> None:
    done = hil_cli("response", str(MPC), "--inject", "i_q_ref", "--measure", "i_q",
                   "--amplitude", "1", "--out", str(tmp_path / "x"), "--no-progress")
    assert done.returncode == 2
    assert "needs a current loop" in done.stderr


def test_measured_current_reaching_i_max_stops_the_run(hil_cli: HilCli,
                                                       tmp_path: Path) -> None:
    """The rigid-body estimate (the amplitude itself at i_q_ref) lets a 1.95 A sine
    through an i_max of 2 A; the current loop's peak (+0.5 dB near 200 Hz: x 1.06), noise
    and PWM ripple carry the measured current to 2 A: the run stops there (exit 1) and
    says when."""
    text = (DATA / "foc_current_loop.toml").read_text(encoding="utf-8")
    config = tmp_path / "low_i_max.toml"
    config.write_text(text.replace("i_max = 40.0", "i_max = 2.0"), encoding="utf-8")
    out = tmp_path / "stop"
    done = hil_cli("response", str(config), "--inject", "i_q_ref", "--measure", "i_q",
                   "--amplitude", "1.95", "--signal", "sine", "--f-min", "200",
                   "--out", str(out), "--no-progress")
    assert done.returncode == 1, done.stderr
    assert re.search(r"stopped at t = [0-9.]+ s: the measured current \|i_dq\| = [0-9.]+ A "
                     r"reached i_max = 2 A", done.stderr), done.stderr
    assert not (out / "response.csv").exists()


def test_unknown_signal_exits_2(hil_cli: HilCli, tmp_path: Path) -> None:
    done = hil_cli("response", str(MPC), "--inject", "theta_ref", "--measure", "speed",
                   "--amplitude", "1e-4", "--out", str(tmp_path / "x"), "--no-progress")
    assert done.returncode == 2
    assert "--measure: unknown signal(s) speed" in done.stderr
