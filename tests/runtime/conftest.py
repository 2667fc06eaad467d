"""Shortened paper cycles for the closed-loop and bench tests: a ramp and a load step."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.shipped import config_text, shortened

ROOT = Path(__file__).resolve().parents[2]
CONFIG_DIR = ROOT / "bench_configs"


def _short_copy(directory: Path, name: str, **kwargs: float) -> Path:
    """A shortened copy (:func:`tests.shipped.shortened`) of shipped config ``name``."""
    path = directory / f"{name}.toml"
    path.write_text(shortened(config_text(CONFIG_DIR / f"{name}.toml"), **kwargs),
                    encoding="utf-8")
    return path


@pytest.fixture
def short_config(tmp_path: Path):  # type: ignore[no-untyped-def]
    """Factory: ``short_config("paper_foc")`` -> path of a shortened copy in tmp_path."""

    def make(name: str, **kwargs: float) -> Path:
        return _short_copy(tmp_path, name, **kwargs)

    return make


@pytest.fixture(scope="session")
def session_short_config(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    """``short_config`` for module- or session-scoped fixtures (a fresh directory per call)."""

    def make(name: str, **kwargs: float) -> Path:
        return _short_copy(tmp_path_factory.mktemp("short"), name, **kwargs)

    return make


@pytest.fixture(scope="session")
def recorded_lockstep(session_short_config) -> tuple[Path, Path]:  # type: ignore[no-untyped-def]
    """(config, recording): a lockstep `hil bench --log bus.asc` run of a shortened paper
    cycle (full MPC, designed weights, 20 ms = 800 steps, a load step at 12 ms); the
    recording lies in the run folder, next to the manifest.json with the run's E2E key."""
    import subprocess
    import sys

    config = session_short_config("paper_mpc_position_designed", duration=0.02, load_at=0.012)
    log = config.parent / "run" / "bus.asc"
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli.main", "bench", str(config), "--out",
         str(config.parent / "run"), "--no-progress", "--log", str(log)],
        capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    return config, log
