"""Campaign files and options: every mistake is one clear message and exit 2; an unreachable
scheduler exit 3; the shipped campaigns expand to what they promise."""

from __future__ import annotations

import socket
import tomllib
from typing import TYPE_CHECKING

import pytest

from hil.campaign import tomlw
from hil.campaign.cells import expand
from hil.campaign.spec import load_campaign
from hil.runtime.manifest import code_version
from tests.campaign.conftest import CONFIGS, HIL, ROOT, campaign_text, write_campaign
from tests.hilcli import run_hil

if TYPE_CHECKING:
    from pathlib import Path

GOOD = campaign_text(seeds="[1]")

BAD = [
    ("unknown top-level key", GOOD + "\n[extra]\nx = 1\n", "unknown key 'extra'"),
    ("no axes", "[campaign]\nname = 'x'\n", "[axes] is required"),
    ("unknown axis", GOOD.replace("seeds =", "seedz = [1]\nseeds ="), "unknown key 'seedz'"),
    ("missing config", GOOD.replace("paper_foc.toml", "no_such.toml"), "no_such.toml: no such"),
    ("unknown check", GOOD.replace('check = "stays_within"', 'check = "is_nice"'),
     "check must be one of"),
    ("bad check argument", GOOD.replace('hi = 60.0', 'hi = 60.0\nwidth = 2'),
     "unexpected keyword argument 'width'"),
    ("missing check argument", GOOD + '\n[[criteria]]\ncheck = "settles_within"\n'
     'signal = "theta"\n', "missing a required argument"),
    ("when names no label", GOOD + '\n[[criteria]]\ncheck = "no_deadline_misses"\n'
     'when = { config = "paper_xyz" }\n', "config has no label 'paper_xyz'"),
    ("when names no axis", GOOD + '\n[[criteria]]\ncheck = "no_deadline_misses"\n'
     'when = { colour = "red" }\n', "no axis 'colour'"),
    ("bad fault", GOOD.replace('"current_offset@0.001:phase=a,offset=0.5"', '"drop@soon"'),
     "start and duration must be seconds"),
    ("duplicate label", GOOD.replace('faults = ["none",', 'faults = ["none", "none",'),
     "'none' appears twice"),
    ("unknown config key in the grid", campaign_text(
        seeds="[1]", axes_extra='[axes.grid]\n"controller.colour" = [1, 2]'), "colour"),
    ("bad mode", GOOD.replace("seeds = [1]", 'seeds = [1]\nmodes = ["warp"]'),
     "'warp' is not one of"),
    ("bad duration", GOOD.replace("duration_s = 0.005", "duration_s = -1"),
     "duration_s must be > 0"),
    ("not TOML", "[campaign\n", "not valid TOML"),
]


@pytest.mark.parametrize(("text", "needle"), [(t, n) for _, t, n in BAD],
                         ids=[name for name, _, _ in BAD])
def test_a_bad_campaign_file_is_one_clear_error_exit_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, needle: str) -> None:
    campaign = write_campaign(tmp_path, text)
    result = run_hil(capsys, "campaign", str(campaign), "--out", str(tmp_path / "out"))
    assert result.returncode == 2, result.stderr
    assert needle in result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "out" / "results.csv").exists()  # nothing ran


@pytest.mark.parametrize(("options", "needle"), [
    (["--workers", "0"], "--workers must be >= 1"),
    (["--dask-local", "0"], "--dask-local must be >= 1"),
    (["--retries", "-1"], "--retries must be 0..10"),
    (["--scheduler", "localhost:8786"], "expected tcp://HOST:PORT"),
    (["--dask-local", "2", "--workers", "2"], "not allowed with argument"),
    (["--only", "ffffffffffff"], "no cell in this campaign"),
])
def test_bad_options_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                            options: list[str], needle: str) -> None:
    campaign = write_campaign(tmp_path, GOOD)
    result = run_hil(capsys, "campaign", str(campaign), "--out", str(tmp_path / "out"),
                     *options)
    assert result.returncode == 2, result.stderr
    assert needle in result.stderr


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_an_unreachable_scheduler_exits_3_without_falling_back(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("distributed")
    campaign = write_campaign(tmp_path, GOOD)
    address = f"tcp://127.0.0.1:{_free_port()}"
    result = run_hil(capsys, "campaign", str(campaign), "--out", str(tmp_path / "out"),
                     "--scheduler", address, "--no-progress")
    assert result.returncode == 3, result.stderr
    assert f"cannot reach the Dask scheduler at {address}" in result.stderr
    assert not list((tmp_path / "out").glob("runs/*/row.json"))  # no run on another executor


def test_without_distributed_a_dask_option_exits_2_with_the_install_hint(
        tmp_path: Path) -> None:
    import subprocess

    # a `distributed` that cannot be imported, first on the path: the package is missing
    shadow = tmp_path / "shadow" / "distributed"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("raise ImportError('no distributed here')\n")
    campaign = write_campaign(tmp_path, GOOD)
    for option in (["--dask-local", "2"], ["--scheduler", "tcp://127.0.0.1:8786"]):
        proc = subprocess.run([*HIL, "campaign", str(campaign), "--out", str(tmp_path / "o"),
                               *option], capture_output=True, text=True, timeout=300,
                              check=False, cwd=ROOT,
                              env={"PYTHONPATH": str(shadow.parent), "PATH": "/usr/bin:/bin"})
        assert proc.returncode == 2, proc.stderr
        assert "pip install 'pmsm-hil-bench[cluster]'" in proc.stderr


def test_the_shipped_campaigns_expand_to_their_promised_cells() -> None:
    code = code_version()
    smoke = load_campaign(ROOT / "bench_configs" / "campaigns" / "smoke.toml")
    cells = expand(smoke, code)
    assert len(cells) >= 24
    assert all(c.task.mode == "offline" for c in cells)
    paper = load_campaign(ROOT / "bench_configs" / "campaigns" / "paper.toml")
    cells = expand(paper, code)
    labels = paper.axis_labels()
    assert len(labels["config"]) == 3
    assert len(labels["scenario"]) == 3
    assert len(labels["faults"]) == 5
    assert "none" not in labels["faults"]
    assert len(labels["seed"]) == 3
    assert len(cells) == 3 * 3 * 5 * 3


def test_cell_ids_address_the_content() -> None:
    code = code_version()
    path = CONFIGS / "campaigns" / "smoke.toml"
    campaign = load_campaign(path)
    a = expand(campaign, code)
    b = expand(load_campaign(path), code)
    assert [c.id for c in a] == [c.id for c in b]  # stable
    assert len({c.id for c in a}) == len(a)  # seed, fault, scenario, config all count
    other = expand(campaign, {**code, "git_commit": "0" * 40})
    assert not {c.id for c in a} & {c.id for c in other}  # another code version: new cells


def test_config_documents_round_trip_through_toml_text() -> None:
    for path in sorted(CONFIGS.glob("*.toml")):
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
        assert tomllib.loads(tomlw.dumps(doc)) == doc, path
    tricky = {"a": {"b": [[0.1, 2.0], [0.3, -1e-05]], "c": [{"k": "x y", "v": True}]},
              "s": 'quote " and \\ back', "f": float("inf"), "dotted key": 1}
    assert tomllib.loads(tomlw.dumps(tricky)) == tricky
