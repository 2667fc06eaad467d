"""Ctrl-C keeps every finished run and the same command resumes with only what was missing;
a failing cell carries its check's message and ``--only CELL`` reproduces it."""

from __future__ import annotations

import json
import signal
from dataclasses import replace
from pathlib import Path

import pytest

from hil.testing import checks
from hil.testing.result import BenchRun
from tests.campaign.conftest import (
    WALL_CLOCK_KEYS,
    campaign_text,
    finished_runs,
    hil,
    read_jsonl,
    start_hil,
    wait_for_runs,
    write_campaign,
)

pytestmark = pytest.mark.timeout(900)


def test_ctrl_c_keeps_finished_runs_and_the_rerun_runs_only_the_rest(tmp_path: Path) -> None:
    campaign = write_campaign(tmp_path, campaign_text(duration_s=0.04))
    out = tmp_path / "out"
    cmd = ("campaign", str(campaign), "--out", str(out), "--workers", "1", "--no-progress")
    proc = start_hil(*cmd)
    wait_for_runs(out, 3, proc)
    proc.send_signal(signal.SIGINT)
    _stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 130, stderr
    kept = {p.parent.name: p.read_bytes() for p in finished_runs(out)}
    assert 3 <= len(kept) < 24
    rows = read_jsonl(out / "results.jsonl")  # the tables hold what finished
    assert sorted(r["cell"] for r in rows) == sorted(kept)
    again = hil(*cmd)
    assert again.returncode == 0, again.stderr
    assert f"{len(kept)} already finished, {24 - len(kept)} to run" in again.stderr
    assert {name: (out / "runs" / name / "row.json").read_bytes() for name in kept} == kept
    rows = read_jsonl(out / "results.jsonl")
    assert len(rows) == 24
    assert len({r["cell"] for r in rows}) == 24
    assert all(r["passed"] for r in rows)
    nothing = hil(*cmd)  # all finished: nothing runs, exit 0
    assert nothing.returncode == 0
    assert "24 already finished, 0 to run" in nothing.stderr


FAILING = """
[[criteria]]        # fails for FOC on purpose: no drive tracks within a nanoradian
check = "metric_below"
key = "position_error_rms_rad"
limit = 1e-9
when = { config = "paper_foc" }

[[criteria]]
check = "stays_within"
signal = "position_error"
tol = 1e-9
start = 0.002
when = { config = "paper_foc", faults = "none" }
"""


def test_a_failing_cell_carries_the_check_message_and_only_reruns_it(tmp_path: Path) -> None:
    text = campaign_text(seeds="[1]", criteria=FAILING).replace(
        f', "{Path(__file__).resolve().parents[2]}/bench_configs/scenarios/paper_cycle.toml"', "")
    campaign = write_campaign(tmp_path, text)
    out = tmp_path / "out"
    first = hil("campaign", str(campaign), "--out", str(out), "--workers", "2",
                "--no-progress")
    assert first.returncode == 1, first.stderr
    rows = read_jsonl(out / "results.jsonl")
    assert len(rows) == 6
    failed = [r for r in rows if not r["passed"]]
    assert {r["config"] for r in failed} == {"paper_foc"}
    assert len(failed) == 2
    assert all(r["status"] == "failed" for r in failed)
    # the row's message is what the pytest plugin's checks say about the stored run
    for row in failed:
        cell = row["cell"]
        run = replace(BenchRun.load(out / "runs" / cell, name=cell, mode="offline"),
                      artifacts=Path("runs") / cell)
        messages = []
        with pytest.raises(checks.HilAssertionError) as exc:
            checks.metric_below(run, "position_error_rms_rad", 1e-9)
        messages.append(str(exc.value))
        if row["faults"] == "none":
            with pytest.raises(checks.HilAssertionError) as exc:
                checks.stays_within(run, "position_error", tol=1e-9, start=0.002)
            messages.append(str(exc.value))
        assert row["message"] == "\n\n".join(messages)
        assert row["message"].startswith("metric_below(position_error_rms_rad) failed")
        measured = row["message"].splitlines()[2].strip()  # "measured: ..."
        assert f"{cell} failed: metric_below(position_error_rms_rad) failed: {measured}" \
            in first.stdout
    target = next(r for r in failed if r["faults"] == "none")
    before = json.loads((out / "runs" / target["cell"] / "row.json").read_text())
    again = hil("campaign", str(campaign), "--out", str(out), "--only", target["cell"],
                "--no-progress")
    assert again.returncode == 1, again.stderr
    assert "1 runs (0 already finished, 1 to run)" in again.stderr
    after = json.loads((out / "runs" / target["cell"] / "row.json").read_text())
    assert after["message"] == before["message"]
    assert after["passed"] is False
    strip = WALL_CLOCK_KEYS | {"worker"}
    assert {k: v for k, v in after["metrics"].items() if k not in strip} == \
        {k: v for k, v in before["metrics"].items() if k not in strip}
    assert len(read_jsonl(out / "results.jsonl")) == 6  # the tables still cover every cell


@pytest.mark.slow
def test_a_lockstep_cell_gives_the_offline_cells_figures(tmp_path: Path) -> None:
    # the same runs offline and as hil bench --mode lockstep over the embedded hub
    configs = Path(__file__).resolve().parents[2] / "bench_configs"
    campaign = write_campaign(tmp_path, f"""
[campaign]
duration_s = 0.005
[axes]
configs = ["{configs}/paper_mpc_position_designed.toml"]
faults = ["none", "drop@0.001:every=5,target=measurement"]
modes = ["offline", "lockstep"]
[[criteria]]
check = "stays_within"
signal = "current"
hi = 60.0
""")
    out = tmp_path / "out"
    result = hil("campaign", str(campaign), "--out", str(out), "--workers", "2",
                 "--no-progress")
    assert result.returncode == 0, result.stderr
    rows = read_jsonl(out / "results.jsonl")
    assert sorted(r["mode"] for r in rows) == ["lockstep", "lockstep", "offline", "offline"]
    for faults in ("none", "drop@0.001:every=5,target=measurement"):
        offline, lockstep = (next(r for r in rows if r["faults"] == faults and r["mode"] == m)
                             for m in ("offline", "lockstep"))
        assert (out / "runs" / lockstep["cell"] / "timing.json").is_file()
        assert lockstep["bus.frames.Measurement"] > 0  # it ran over the bus
        same = set(offline) - WALL_CLOCK_KEYS - {"cell", "mode", "worker", "attempts"}
        assert {k: lockstep[k] for k in same} == {k: offline[k] for k in same}
