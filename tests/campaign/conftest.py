"""A tiny campaign (24 offline runs of a few ms of simulated time) written per test, and the
real `hil campaign` command as a child process."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "bench_configs"
HIL = [sys.executable, "-m", "hil.cli.main"]
WALL_CLOCK_KEYS = {"firmware_step_median_us", "loop_wall_s", "run_wall_s"}
"""Keys that measure the host's wall clock, not the run (they differ run to run)."""
WHERE_KEYS = {"worker", "attempts"}
"""Keys that say where and how often a run was carried out, not what it gave."""


def campaign_text(*, duration_s: float = 0.005, seeds: str = "[1, 2]", extra: str = "",
                  axes_extra: str = "", criteria: str | None = None) -> str:
    """3 controllers x 2 scenarios x 2 fault schedules x ``seeds``: 24 runs with 2 seeds.

    The fault schedules are none and a physical current-sensor offset (no link faults: those
    run the link twin, 10x slower per run)."""
    if criteria is None:
        criteria = """
[[criteria]]        # the current stays inside the inverter's limit (i_max = 40 A + ripple)
check = "stays_within"
signal = "current"
hi = 60.0
"""
    return f"""
[campaign]
name = "tiny"
duration_s = {duration_s}
{extra}

[axes]
configs = ["{CONFIGS}/paper_mpc_position_designed.toml", "{CONFIGS}/paper_mpc_speed_p.toml",
           "{CONFIGS}/paper_foc.toml"]
scenarios = ["{CONFIGS}/scenarios/position_move.toml", "{CONFIGS}/scenarios/paper_cycle.toml"]
faults = ["none", "current_offset@0.001:phase=a,offset=0.5"]
seeds = {seeds}
{axes_extra}
{criteria}
"""


def write_campaign(folder: Path, text: str, name: str = "campaign.toml") -> Path:
    """Write a campaign file into ``folder``."""
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


def hil(*args: str, timeout: float = 900.0) -> subprocess.CompletedProcess[str]:
    """The real `hil` command, its output captured."""
    return subprocess.run([*HIL, *args], capture_output=True, text=True, timeout=timeout,
                          check=False, cwd=ROOT)


def start_hil(*args: str) -> subprocess.Popen[str]:
    """The real `hil` command started in the background."""
    return subprocess.Popen([*HIL, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=ROOT, env={**os.environ, "PYTHONUNBUFFERED": "1"})


def finished_runs(out: Path) -> list[Path]:
    """The row.json of every finished run under ``out/runs``."""
    return sorted(out.glob("runs/*/row.json"))


def wait_for_runs(out: Path, n: int, proc: subprocess.Popen[str], timeout: float = 600.0) -> None:
    """Block until ``n`` runs have finished (the command still running)."""
    deadline = time.monotonic() + timeout
    while len(finished_runs(out)) < n:
        if proc.poll() is not None:
            _out, err = proc.communicate()
            pytest.fail(f"hil campaign ended (exit {proc.returncode}) before {n} runs:\n{err}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"fewer than {n} runs after {timeout} s")
        time.sleep(0.02)


def read_csv(path: Path) -> list[dict[str, str]]:
    """results.csv as dicts."""
    with path.open(newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """results.jsonl as dicts."""
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()]


def comparable(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows without the wall-clock and where-it-ran keys."""
    return [{k: v for k, v in r.items() if k not in WALL_CLOCK_KEYS | WHERE_KEYS} for r in rows]
