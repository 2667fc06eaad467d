"""Several configs and amplitudes in one `hil response`: one CSV and JSON with every run,
the FCS-MPC amplitude spread, one Bode figure, and `hil report` showing them."""

from __future__ import annotations

import csv
import json
from typing import TYPE_CHECKING

from tests.response.conftest import ROOT

if TYPE_CHECKING:
    from pathlib import Path

    from tests.hilcli import HilCli

CONFIGS = (ROOT / "bench_configs" / "paper_mpc_speed_p.toml",
           ROOT / "bench_configs" / "paper_foc.toml")


def test_configs_and_amplitudes_overlay_and_report(hil_cli: HilCli, tmp_path: Path) -> None:
    """Speed responses (omega_ref -> omega) of P+MPC and FOC at 0.2 and 0.4 rad/s, 20-400 Hz
    (6 frequencies, 2 periods of 0.1 s: 0.32 s simulated each)."""
    out = tmp_path / "speed"
    done = hil_cli("response", *(str(c) for c in CONFIGS), "--inject", "omega_ref",
                   "--measure", "omega", "--amplitude", "0.2,0.4", "--f-min", "20",
                   "--f-max", "400", "--points", "6", "--periods", "2", "--out", str(out),
                   "--no-progress")
    assert done.returncode == 0, done.stderr
    with (out / "response.csv").open(encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    labels = sorted({r["run"] for r in rows})
    assert labels == ["paper_foc-a0.2", "paper_foc-a0.4", "paper_mpc_speed_p-a0.2",
                      "paper_mpc_speed_p-a0.4"]
    assert len(rows) == 4 * 6
    assert list(rows[0]) == ["run", "frequency_hz", "omega_gain_db", "omega_phase_deg",
                             "omega_coherence"]
    data = json.loads((out / "response.json").read_text(encoding="utf-8"))
    assert [r["label"] for r in data["runs"]] == ["paper_mpc_speed_p-a0.2",
                                                  "paper_mpc_speed_p-a0.4",
                                                  "paper_foc-a0.2", "paper_foc-a0.4"]
    spread = data["amplitude_spread"]
    assert spread["paper_mpc_speed_p"]["amplitudes"] == [0.2, 0.4]
    assert spread["paper_mpc_speed_p"]["signals"]["omega"]["gain_db_max"] >= 0.0
    assert "depends on the stimulus amplitude" in data["note"]
    assert "spread up to" in done.stdout
    assert (out / "bode.png").stat().st_size > 10_000
    # each measurement is a scenario file that replays with hil simulate
    assert (out / "runs" / "paper_foc-a0.2" / "scenario.toml").is_file()
    report = tmp_path / "report"
    done = hil_cli("report", str(out), "--out", str(report))
    assert done.returncode == 0, done.stderr
    page = (report / "index.html").read_text(encoding="utf-8")
    assert "<h2 id='response'>Frequency response</h2>" in page
    bw = data["runs"][2]["signals"]["omega"]["bandwidth_hz"]
    shown = "–" if bw is None else f"{bw:.1f}"
    assert "<td>paper_foc-a0.2</td><td>foc</td><td>omega_ref → omega</td>" in page
    assert f"<td>{shown}</td>" in page
    assert "Bode: speed" in page
