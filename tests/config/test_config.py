"""Config loading: every shipped config loads; bad input gives one clear error."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from firmware_model.config import ControllerKind
from hil.config import BenchConfig, BenchMode
from hil.errors import ConfigError
from tests.shipped import config_text

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = sorted((ROOT / "bench_configs").glob("*.toml"))
PAPER = ROOT / "bench_configs" / "paper_mpc_position_designed.toml"


def test_shipped_configs_are_present() -> None:
    names = {p.stem for p in CONFIGS}
    assert {"paper_mpc_position_si", "paper_mpc_position_el", "paper_mpc_position_designed",
            "paper_mpc_speed_p", "paper_foc"} <= names


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.stem)
def test_shipped_config_loads(path: Path) -> None:
    cfg = BenchConfig.from_toml(path)
    if path.stem.startswith("paper_"):
        assert cfg.motor.k_t == pytest.approx(0.07)
        assert cfg.inverter.u_dc == 48.0
    assert cfg.scenario.duration == pytest.approx(0.35)
    assert cfg.timing.mode in (BenchMode.LOCKSTEP, BenchMode.REALTIME)
    if cfg.firmware.kind is ControllerKind.FOC:
        assert cfg.control_period == pytest.approx(100e-6)
    else:
        assert cfg.control_period == pytest.approx(25e-6)
        assert cfg.firmware.weights is not None


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    return path


def inline_paper_text() -> str:
    """The designed paper config with its scenario file pasted in as an inline [scenario]."""
    assert 'scenario = "scenarios/paper_cycle.toml"' in PAPER.read_text(encoding="utf-8")
    return config_text(PAPER)


def _mutated(old: str, new: str) -> str:
    text = inline_paper_text()
    assert old in text
    return text.replace(old, new, 1)


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ("l_d = 0.33e-3", "l_d = -0.33e-3", "motor.l_d: must be > 0"),
        ("t_s = 25e-6", "t_s = 0.0", "controller.t_s: must be > 0"),
        ("t_s = 25e-6", "t_s = \"fast\"", "controller.t_s: expected a number"),
        ("p = 5", "p = 5\npoles = 10", "unknown key(s): motor.poles"),
        ("kind = \"mpc_position\"", "kind = \"pid\"", "controller.kind: must be one of"),
        ("seed = 1", "seed = 1.5", "scenario.seed: expected an integer"),
        ("[bus]", "[bus]\nbitrate = \"fast\"", "bus.bitrate: expected a positive integer"),
        ("load_steps = [[0.15, 0.4], [0.30, 0.2]]", "load_steps = [[0.3, 0.4], [0.1, 0.2]]",
         "scenario.load_steps"),
        ("[bus]", "[safety]\nsafe_state = \"off\"\n[bus]", "safety.safe_state: must be one of"),
        ("[bus]", "[safety]\ni_trip = -1.0\n[bus]", "safety.i_trip: must be > 0"),
        ("[bus]", "[safety]\nomega_trip = 0\n[bus]", "safety.omega_trip: must be > 0"),
        ("[bus]", "[safety]\nmissed_command = \"skip\"\n[bus]",
         "safety.missed_command: must be one of"),
        ("[bus]", "[safety]\nsafe_hold_s = -1.0\n[bus]", "safety.safe_hold_s: must be >= 0"),
        ("[bus]", "[safety]\nhold_max_ticks = 0\n[bus]", "safety.hold_max_ticks"),
        ("[bus]", "[safety]\ni_tirp = 30.0\n[bus]", "unknown key(s): safety.i_tirp"),
    ],
)
def test_bad_values_name_the_file_and_key(tmp_path: Path, old: str, new: str,
                                          expected: str) -> None:
    path = _write(tmp_path, _mutated(old, new))
    with pytest.raises(ConfigError, match=r"bad\.toml") as info:
        BenchConfig.from_toml(path)
    assert expected in str(info.value)


def test_missing_file_and_invalid_toml(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read config"):
        BenchConfig.from_toml(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="not valid TOML"):
        BenchConfig.from_toml(_write(tmp_path, "[motor\n"))


def test_cli_reports_a_bad_config_with_exit_code_2_and_no_traceback(tmp_path: Path) -> None:
    path = _write(tmp_path, _mutated("r_s = 0.12", "r_s = 0"))
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli.main", "simulate", str(path), "--out",
         str(tmp_path / "out")],
        capture_output=True, text=True, timeout=120, check=False,
    )
    assert proc.returncode == 2
    assert "error:" in proc.stderr
    assert "motor.r_s" in proc.stderr
    assert "bad.toml" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_safety_defaults_and_values() -> None:
    """Defaults: ASC, trip at 90 % of the ADC's 64 A full scale, over-speed where the line
    back-EMF amplitude reaches u_dc, zero voltage for a missed command."""
    from hil.plant.params import MissedCommand, SafeState

    cfg = BenchConfig.from_toml(PAPER)
    s = cfg.safety
    assert s.safe_state is SafeState.ASC
    assert s.i_trip == pytest.approx(0.9 * 2048 / 32)
    assert s.omega_trip == pytest.approx(48.0 / (3**0.5 * 5 * 0.07 / 7.5))
    assert s.missed_command is MissedCommand.ZERO
    text = PAPER.read_text(encoding="utf-8").replace(
        "[bus]", '[safety]\nsafe_state = "freewheel"\ni_trip = 45.0\nomega_trip = 400.0\n'
        'missed_command = "hold"\nsafe_hold_s = 0.01\n[bus]', 1)
    cfg = BenchConfig.from_dict(tomllib.loads(text), path=PAPER)  # finds its scenario file
    assert (cfg.safety.safe_state, cfg.safety.i_trip, cfg.safety.omega_trip,
            cfg.safety.missed_command, cfg.safety.safe_hold_s) == (
        SafeState.FREEWHEEL, 45.0, 400.0, MissedCommand.HOLD, 0.01)
