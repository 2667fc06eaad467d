"""Design inputs have physical ranges; designed weights are checked like typed ones.

``[controller.mpc] omega_n = 1e12`` used to design w1 = 3.4e24 and run with 1000x the
position error. The limits follow from the drive (:func:`hil.config.design_input_limits`):
a tenth of the Nyquist rate of T_s, and the loop whose current for one encoder count of
position error reaches i_max (the paper drive: ~7 050 rad/s).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from tomltext import set_keys

from hil.config import BenchConfig
from hil.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
DESIGNED = ROOT / "bench_configs" / "paper_mpc_position_designed.toml"
SPEED = ROOT / "bench_configs" / "paper_mpc_speed_p.toml"


def _with(tmp_path: Path, base: Path, **keys: str) -> Path:
    text = base.read_text(encoding="utf-8").replace(
        'scenario = "scenarios/', f'scenario = "{base.parent}/scenarios/')
    path = tmp_path / base.name
    path.write_text(set_keys(text, "controller.mpc", keys), encoding="utf-8")
    return path


@pytest.mark.parametrize(("base", "key", "value", "usable"), [
    (DESIGNED, "omega_n", "1e12", "must be in 1..7047.59"),  # the paper drive's i_max limit
    (DESIGNED, "omega_n", "0.01", "must be in 1..7047.59"),
    (DESIGNED, "zeta", "1e9", "must be in 0.05..20"),
    (SPEED, "omega_c", "1e6", "must be in 1..12566.4"),  # a tenth of Nyquist at 25 us
])
def test_a_design_input_out_of_its_range_is_refused(tmp_path: Path, base: Path, key: str,
                                                    value: str, usable: str) -> None:
    path = _with(tmp_path, base, **{key: value})
    with pytest.raises(ConfigError, match=f"controller.mpc.{key}: {usable}, got"):
        BenchConfig.from_toml(path)


def test_the_command_refuses_it_with_exit_2(tmp_path: Path) -> None:
    path = _with(tmp_path, DESIGNED, omega_n="1e12")
    proc = subprocess.run([sys.executable, "-m", "hil.cli.main", "check", str(path)],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 2, proc.stderr
    assert "omega_n" in proc.stderr


def test_in_range_design_inputs_still_load(tmp_path: Path) -> None:
    config = BenchConfig.from_toml(_with(tmp_path, DESIGNED, omega_n="7000.0"))
    weights = config.firmware.weights
    assert weights is not None
    assert weights.w1 > 0.0
