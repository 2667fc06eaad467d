"""``hil report CAMPAIGN_DIR``: the summary as one page, every cell linked to its run."""

from __future__ import annotations

from typing import TYPE_CHECKING

import pytest

from tests.campaign.conftest import ROOT, campaign_text, read_jsonl, write_campaign
from tests.hilcli import run_hil

if TYPE_CHECKING:
    from pathlib import Path


@pytest.mark.timeout(900)
def test_report_of_a_campaign_folder_opens_its_summary(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = campaign_text(seeds="[1]").replace(
        f', "{ROOT}/bench_configs/scenarios/paper_cycle.toml"', "")
    campaign = write_campaign(tmp_path, text)
    out = tmp_path / "out"
    ran = run_hil(capsys, "campaign", str(campaign), "--out", str(out), "--workers", "1",
                  "--no-progress")
    assert ran.returncode == 0, ran.stderr
    cells = [r["cell"] for r in read_jsonl(out / "results.jsonl")]
    assert len(cells) == 6
    report = run_hil(capsys, "report", str(out))
    assert report.returncode == 0, report.stderr
    page = (out / "index.html").read_text(encoding="utf-8")
    assert "<h2>Pass matrix</h2>" in page
    assert "<table>" in page
    for cell in cells:
        assert f'href="runs/{cell}/"' in page
        assert (out / "runs" / cell / "metrics.json").is_file()
    # elsewhere, the links still reach the runs
    elsewhere = tmp_path / "report"
    moved = run_hil(capsys, "report", str(out), "--out", str(elsewhere))
    assert moved.returncode == 0, moved.stderr
    assert f'href="../out/runs/{cells[0]}/"' in (elsewhere / "index.html").read_text()
    # a cell's folder is a run folder hil report draws
    one = run_hil(capsys, "report", str(out / "runs" / cells[0]), "--out",
                  str(tmp_path / "one"))
    assert one.returncode == 0, one.stderr
    assert (tmp_path / "one" / "index.html").stat().st_size > 10_000
    # without a campaign folder --out stays required
    missing = run_hil(capsys, "report", str(out / "runs" / cells[0]))
    assert missing.returncode == 2
    assert "--out REPORT is required" in missing.stderr
