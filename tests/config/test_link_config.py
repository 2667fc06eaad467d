"""``[link]``: the E2E receiving keys, their defaults, ranges and errors."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from tomltext import set_keys

from hil.config import BenchConfig, LinkConfig
from hil.errors import ConfigError
from tests.shipped import config_text

PAPER = Path(__file__).resolve().parents[2] / "bench_configs" / "paper_mpc_position_designed.toml"


def _with(tmp_path: Path, keys: dict[str, str]) -> Path:
    path = tmp_path / "link.toml"
    path.write_text(set_keys(config_text(PAPER), "link", keys), encoding="utf-8")
    return path


def test_defaults_and_values(tmp_path: Path) -> None:
    assert BenchConfig.from_toml(PAPER).link == LinkConfig(
        e2e_max_delta_counter=4, e2e_min_ok_to_valid=2, max_invalid_measurements=10)
    cfg = BenchConfig.from_toml(_with(tmp_path, {"e2e_max_delta_counter": "7",
                                                "e2e_min_ok_to_valid": "1",
                                                "max_invalid_measurements": "3"}))
    assert cfg.link == LinkConfig(e2e_max_delta_counter=7, e2e_min_ok_to_valid=1,
                                  max_invalid_measurements=3)


@pytest.mark.parametrize(("key", "value", "expected"), [
    ("e2e_max_delta_counter", "8", "link.e2e_max_delta_counter: must be in 1..7"),
    ("e2e_max_delta_counter", "0", "link.e2e_max_delta_counter: must be in 1..7"),
    ("e2e_min_ok_to_valid", "0", "link.e2e_min_ok_to_valid: must be in 1..255"),
    ("max_invalid_measurements", "1.5", "link.max_invalid_measurements: expected an integer"),
    ("e2e_max_delta", "3", "unknown key(s): link.e2e_max_delta"),
])
def test_bad_values_name_the_key(tmp_path: Path, key: str, value: str, expected: str) -> None:
    with pytest.raises(ConfigError, match=r"link\.toml") as info:
        BenchConfig.from_toml(_with(tmp_path, {key: value}))
    assert expected in str(info.value)


@pytest.mark.timeout(120)
def test_cli_exit_2_for_a_bad_link_key(tmp_path: Path) -> None:
    path = _with(tmp_path, {"e2e_max_delta_counter": "100"})
    for sub in ("firmware", "plant", "bench"):
        proc = subprocess.run([sys.executable, "-m", "hil.cli.main", sub, str(path), "--out",
                               str(tmp_path / sub)], capture_output=True, text=True,
                              timeout=120, check=False)
        assert proc.returncode == 2, (sub, proc.stderr)
        assert "link.e2e_max_delta_counter" in proc.stderr
        assert "Traceback" not in proc.stderr
