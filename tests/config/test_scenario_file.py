"""Scenario files: a config names one (``scenario = "scenarios/x.toml"``) or keeps [scenario]."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hil.config import BenchConfig, inline_scenario
from hil.errors import ConfigError
from hil.runtime.offline import simulate
from tests.config.test_config import PAPER, inline_paper_text

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "bench_configs" / "scenarios"
PAPER_CONFIGS = ("paper_mpc_position_si", "paper_mpc_position_el",
                 "paper_mpc_position_designed", "paper_mpc_speed_p", "paper_foc",
                 "paper_mpc_realtime")


@pytest.mark.parametrize("name", PAPER_CONFIGS)
def test_paper_configs_use_the_paper_cycle_file(name: str) -> None:
    cfg = BenchConfig.from_toml(ROOT / "bench_configs" / f"{name}.toml")
    assert cfg.scenario.source == SCENARIOS / "paper_cycle.toml"
    assert [(m.start, m.omega_target, m.alpha) for m in cfg.scenario.moves] == [
        (0.005, 200.0, 4500.0), (0.2, 0.0, 4500.0)]
    assert cfg.scenario.load.steps == ((0.15, 0.4), (0.30, 0.2))


def test_file_and_inline_scenario_give_the_same_run(tmp_path: Path) -> None:
    inline = tmp_path / "inline.toml"
    inline.write_text(inline_paper_text(), encoding="utf-8")
    a = BenchConfig.from_toml(PAPER)
    b = BenchConfig.from_toml(inline)
    assert b.scenario.source is None
    assert replace(a.scenario, source=None) == b.scenario
    assert a.firmware == b.firmware
    # a short stretch of the cycle: the first ramp (bit for bit, same seed)
    ra = simulate(a.with_duration(0.01))
    rb = simulate(b.with_duration(0.01))
    for key in ("theta", "omega", "i_d", "i_q"):
        assert np.array_equal(getattr(ra.plant, key), getattr(rb.plant, key)), key
    assert ra.firmware.theta_hat == rb.firmware.theta_hat


def test_a_relative_scenario_is_found_next_to_the_config(tmp_path: Path) -> None:
    (tmp_path / "scen").mkdir()
    (tmp_path / "scen" / "short.toml").write_text(
        "duration = 0.002\nseed = 3\n[[moves]]\nstart = 0.0\nomega_target = 10.0\n"
        "alpha = 1000.0\n", encoding="utf-8")
    text = PAPER.read_text(encoding="utf-8").replace(
        'scenario = "scenarios/paper_cycle.toml"', 'scenario = "scen/short.toml"')
    cfg_path = tmp_path / "cfg" / "c.toml"
    cfg_path.parent.mkdir()
    cfg_path.write_text(text.replace('"scen/short.toml"', '"../scen/short.toml"'),
                        encoding="utf-8")
    cfg = BenchConfig.from_toml(cfg_path)
    assert cfg.scenario.duration == 0.002
    assert cfg.scenario.seed == 3
    assert cfg.steps == 80


@pytest.mark.parametrize(
    ("scenario_text", "expected"),
    [
        ("seed = 1\n", "duration: missing"),
        ("duration = 0.1\n[[moves]]\nstart = 0.0\nomega_target = 1.0\nalpha = 1.0\nspeed = 2\n",
         "unknown key(s): moves[0].speed"),
        ("duration = 0.1\nload_steps = [[0.3, 0.4], [0.1, 0.2]]\n", "load_steps"),
        ("duration = [\n", "not valid TOML"),
    ],
)
def test_a_bad_scenario_file_names_the_file_and_key(tmp_path: Path, scenario_text: str,
                                                    expected: str) -> None:
    (tmp_path / "bad_scenario.toml").write_text(scenario_text, encoding="utf-8")
    cfg = tmp_path / "c.toml"
    cfg.write_text(PAPER.read_text(encoding="utf-8").replace(
        "scenarios/paper_cycle.toml", "bad_scenario.toml"), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"bad_scenario\.toml") as info:
        BenchConfig.from_toml(cfg)
    assert expected in str(info.value)


def test_a_missing_scenario_file_exits_2_naming_config_key_and_file(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(PAPER.read_text(encoding="utf-8").replace(
        "scenarios/paper_cycle.toml", "scenarios/nope.toml"), encoding="utf-8")
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli.main", "simulate", str(cfg), "--out",
         str(tmp_path / "out")], capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 2
    # the config file and its key first, then the scenario file that could not be read
    assert "c.toml: scenario: " in proc.stderr
    assert "nope.toml: cannot read scenario file" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_inline_scenario_lets_tools_edit_scenario_keys() -> None:
    import tomllib

    data = tomllib.loads(PAPER.read_text(encoding="utf-8"))
    assert isinstance(data["scenario"], str)
    doc = inline_scenario(data, PAPER, str(PAPER))
    assert doc["scenario"]["moves"][1]["start"] == 0.2
    assert isinstance(data["scenario"], str)  # the input is left alone
    doc["scenario"]["seed"] = 7
    assert BenchConfig.from_dict(doc, source="x", path=PAPER).scenario.seed == 7
