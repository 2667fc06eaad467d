"""A campaign cell's figures are those of the ``hil simulate`` command its row names:
the worker reads the run's chunks as tables and loads the DBC once per process, and
gives the very metrics ``hil simulate`` writes (link faults, physical faults, none)."""

from __future__ import annotations

import json
import shlex
from typing import TYPE_CHECKING

import pytest

from tests.campaign.conftest import CONFIGS, WALL_CLOCK_KEYS, hil, read_jsonl, write_campaign

if TYPE_CHECKING:
    from pathlib import Path

pytestmark = pytest.mark.timeout(600)


def test_each_cell_has_the_metrics_of_its_reproduce_command(tmp_path: Path) -> None:
    campaign = write_campaign(tmp_path, f"""
[campaign]
duration_s = 0.005
[axes]
configs = ["{CONFIGS}/paper_mpc_position_designed.toml", "{CONFIGS}/paper_foc.toml"]
faults = ["none", "current_offset@0.001:phase=a,offset=0.5",
          "drop@0.001:every=5,target=measurement"]
seeds = [3]
""")
    out = tmp_path / "out"
    result = hil("campaign", str(campaign), "--out", str(out), "--workers", "2",
                 "--no-progress")
    assert result.returncode == 0, result.stderr
    rows = read_jsonl(out / "results.jsonl")
    assert len(rows) == 6
    for row in rows:
        stored = json.loads((out / "runs" / row["cell"] / "row.json").read_text())
        argv = shlex.split(stored["reproduce"])
        assert argv[:2] == ["hil", "simulate"], stored["reproduce"]
        again = tmp_path / row["cell"]
        argv[argv.index("--out") + 1] = str(again)  # not into the checkout's runs/
        run = hil(*argv[1:], "--no-progress")
        assert run.returncode == 0, run.stderr
        expected = json.loads((again / "metrics.json").read_text())
        got = stored["metrics"]
        assert set(got) == set(expected)
        assert {k: v for k, v in got.items() if k not in WALL_CLOCK_KEYS} == \
            {k: v for k, v in expected.items() if k not in WALL_CLOCK_KEYS}, row["faults"]
