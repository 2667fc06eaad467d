"""Shortened paper cycles for the closed-loop and bench tests: a ramp and a load step."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.shipped import config_text

ROOT = Path(__file__).resolve().parents[2]
CONFIG_DIR = ROOT / "bench_configs"


def inline_scenario_text(path: Path) -> str:
    """A config's text with the scenario file it names pasted in as an inline [scenario]
    (so a test can edit the cycle as text; the run is the same, test_scenario_file.py)."""
    return config_text(path)


def shortened(text: str, *, duration: float = 0.03, load_at: float = 0.018) -> str:
    """The paper cycle cut short: ramp 5..49 ms is replaced by a 2 ms start to 60 rad/s,
    a 0.4 N*m load step at ``load_at``, end at ``duration``."""
    replacements = {
        "duration = 0.35": f"duration = {duration}",
        "load_steps = [[0.15, 0.4], [0.30, 0.2]]": f"load_steps = [[{load_at}, 0.4]]",
        "start = 0.005\nomega_target = 200.0": "start = 0.002\nomega_target = 60.0",
        "start = 0.2\nomega_target = 0.0": f"start = {duration + 1.0}\nomega_target = 0.0",
    }
    for old, new in replacements.items():
        assert old in text, old
        text = text.replace(old, new)
    return text


@pytest.fixture
def short_config(tmp_path: Path):  # type: ignore[no-untyped-def]
    """Factory: ``short_config("paper_foc")`` -> path of a shortened copy in tmp_path."""

    def make(name: str, **kwargs: float) -> Path:
        text = inline_scenario_text(CONFIG_DIR / f"{name}.toml")
        path = tmp_path / f"{name}.toml"
        path.write_text(shortened(text, **kwargs), encoding="utf-8")
        return path

    return make


@pytest.fixture(scope="session")
def session_short_config(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    """``short_config`` for module- or session-scoped fixtures (a fresh directory per call)."""

    def make(name: str, **kwargs: float) -> Path:
        text = inline_scenario_text(CONFIG_DIR / f"{name}.toml")
        path = tmp_path_factory.mktemp("short") / f"{name}.toml"
        path.write_text(shortened(text, **kwargs), encoding="utf-8")
        return path

    return make


@pytest.fixture(scope="session")
def recorded_lockstep(session_short_config) -> tuple[Path, Path]:  # type: ignore[no-untyped-def]
    """(config, recording): a lockstep `hil bench --log bus.asc` run of a shortened paper
    cycle (full MPC, designed weights, 20 ms = 800 steps, a load step at 12 ms)."""
    import subprocess
    import sys

    config = session_short_config("paper_mpc_position_designed", duration=0.02, load_at=0.012)
    log = config.parent / "bus.asc"
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli.main", "bench", str(config), "--out",
         str(config.parent / "run"), "--no-progress", "--log", str(log)],
        capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    return config, log
