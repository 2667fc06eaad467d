"""The fault schedule: three sources concatenated and echoed, validated up front through the
real `hil` command (exit 2 with one line naming the entry and a did-you-mean)."""

from __future__ import annotations

import json
import subprocess
import sys
from typing import TYPE_CHECKING

import pytest

from hil.cli.main import main
from hil.errors import ConfigError
from hil.faults.report import scheduled_miss_ticks
from hil.faults.schedule import FaultEntry, FaultKind, FaultSchedule, parse_cli_fault

if TYPE_CHECKING:
    from pathlib import Path

HIL = [sys.executable, "-m", "hil.cli.main"]

SCENARIO_FAULT = """
[[scenario.faults]]
kind = "corrupt_crc"
start_s = 0.002
duration_s = 0.001
every = 3
target = "command"
"""

FAULT_FILE = """
[[faults]]
kind = "duplicate"
start_s = 0.003
every = 4
target = "measurement"
"""


@pytest.mark.timeout(300)
def test_three_sources_are_concatenated_and_echoed_in_metrics(short_path, tmp_path: Path
                                                              ) -> None:
    config = short_path(extra=SCENARIO_FAULT, duration=0.006)
    faults = tmp_path / "f.toml"
    faults.write_text(FAULT_FILE, encoding="utf-8")
    out = tmp_path / "out"
    proc = subprocess.run(
        [*HIL, "simulate", str(config), "--out", str(out), "--no-progress", "--faults",
         str(faults), "--fault", "drop@0.001+0.002:every=25,target=measurement"],
        capture_output=True, text=True, timeout=240, check=False)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    schedule = metrics["fault_schedule"]
    assert [e["kind"] for e in schedule] == ["corrupt_crc", "duplicate", "drop"]
    assert schedule[0]["source"].endswith("scenario.faults[0]")
    assert schedule[1]["source"].endswith("faults[0]")
    assert "f.toml" in schedule[1]["source"]
    assert schedule[2]["source"].startswith("--fault")
    assert schedule[1]["duration_s"] is None  # absent = to the end
    assert schedule[2] == {"kind": "drop", "start_s": 0.001, "duration_s": 0.002,
                           "target": "measurement", "every": 25, "source": schedule[2]["source"]}
    # each fault acted inside its window and the drive saw it
    by_kind = {f["kind"]: f for f in metrics["faults"]}
    assert by_kind["drop"]["frames_affected"] == 80 // 25
    assert 0.001 <= by_kind["drop"]["injected_at_s"] < 0.003
    assert by_kind["corrupt_crc"]["detected_by"] == "plant E2E receiver: GateCommand rejected"
    assert by_kind["duplicate"]["detected_by"] == "firmware E2E receiver: Measurement rejected"


@pytest.mark.parametrize(("argv_tail", "needle"), [
    (["--fault", "dorp@0:every=25"], "did you mean 'drop'"),
    (["--fault", "drop@0:evry=25"], "did you mean 'every'"),
    (["--fault", "drop@0:every=25,rate=0.1"], "exactly one of every or rate"),
    (["--fault", "drop@0:rate=1.5"], "rate: must be in 0..1"),
    (["--fault", "drop@0:every=0"], "every: must be in 1"),
    (["--fault", "drop:every=25"], "expected KIND@START_S"),
    (["--fault", "drop@-1:every=2"], "start_s: must be finite and >= 0"),
    (["--fault", "drop@0+0:every=2"], "duration_s: must be > 0"),
    (["--fault", "drop@0:every=2,target=Measurment"], "did you mean 'Measurement'"),
    (["--fault", "open_phase@0:phase=d"], "must be one of a, b, c"),
    (["--fault", "current_gain@0"], "needs parameter 'gain'"),
    (["--fault", "babble@0:rate_hz=100"], "cannot be injected in offline mode"),
    (["--fault", "silence@0:target=GateCommand"], "silence takes measurement"),
])
def test_bad_fault_exits_2_with_one_line(argv_tail: list[str], needle: str, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["simulate", "bench_configs/paper_foc.toml", "--out", str(tmp_path / "o"),
                 "--no-progress", *argv_tail])
    err = capsys.readouterr().err
    assert code == 2
    assert needle in err, err
    assert err.startswith("error: ")
    assert err.count("\n") == 1
    assert not (tmp_path / "o" / "metrics.json").exists()


def test_bad_fault_files_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cases = {
        "binary.toml": b"\xff\xfe[[faults]]\n",
        "other.toml": b'[[faults]]\nkind = "drop"\nevery = 2\n[extra]\nx = 1\n',
        "kind.toml": b'[[faults]]\nkind = "corrupt"\n',
        "type.toml": b'[[faults]]\nkind = "delay"\nperiods = "three"\n',
    }
    needles = {"binary.toml": "not UTF-8", "other.toml": "only [[faults]]",
               "kind.toml": "did you mean 'corrupt_crc'", "type.toml": "expected an integer"}
    for name, data in cases.items():
        path = tmp_path / name
        path.write_bytes(data)
        code = main(["simulate", "bench_configs/paper_foc.toml", "--out", str(tmp_path / "o"),
                     "--faults", str(path)])
        err = capsys.readouterr().err
        assert code == 2, name
        assert needles[name] in err, err
        assert str(path) in err, err
    code = main(["simulate", "bench_configs/paper_foc.toml", "--out", str(tmp_path / "o"),
                 "--faults", str(tmp_path / "missing.toml")])
    assert code == 2
    assert "cannot read fault file" in capsys.readouterr().err


@pytest.mark.parametrize("old", ["drop_measurement_every = 25", "drop_command_every = 3"])
def test_old_faults_table_exits_2_naming_the_new_form(old: str, short_path, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    path = short_path(extra=f"\n[faults]\n{old}\n")
    code = main(["simulate", str(path), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2
    assert "[[scenario.faults]]" in err
    assert "--fault drop@0:every=25" in err
    assert old.split(" =", maxsplit=1)[0] in err


@pytest.mark.not_real_time  # a refusal that names realtime in its message
def test_bench_refuses_babble_in_lockstep(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["bench", "bench_configs/paper_foc.toml", "--out", str(tmp_path / "o"),
                 "--fault", "babble@0:rate_hz=100", "--mode", "lockstep"])
    assert code == 2
    assert "realtime" in capsys.readouterr().err


def test_cli_form_round_trips_every_kind() -> None:
    samples = {
        FaultKind.DROP: "every=3", FaultKind.CURRENT_OFFSET: "offset=1.5",
        FaultKind.CURRENT_GAIN: "gain=1.1", FaultKind.CURRENT_NOISE: "std=0.5",
        FaultKind.ENCODER_GLITCH: "counts=100", FaultKind.ENCODER_NOISE: "std_counts=3",
        FaultKind.DC_LINK_SAG: "u_dc=24", FaultKind.LOAD_IMPULSE: "torque=0.5",
    }
    for kind in FaultKind:
        text = f"{kind.value}@0.1+0.2" + (f":{samples[kind]}" if kind in samples else "")
        entry = parse_cli_fault(text)
        assert entry.kind is kind
        assert (entry.start_s, entry.duration_s) == (0.1, 0.2)
        assert entry.active(0.15)
        assert not entry.active(0.31)
        assert not entry.active(0.05)
        assert parse_cli_fault(entry.label()) == entry.__class__(
            kind=entry.kind, start_s=entry.start_s, duration_s=entry.duration_s,
            params=entry.params, source=f"--fault {entry.label()!r}")
    with pytest.raises(ConfigError, match="did you mean 'stall'"):
        parse_cli_fault("stal@0")


def test_the_misses_a_schedule_causes_are_the_ticks_after_its_faulted_frames() -> None:
    """``scheduled_miss_ticks``: the node records list the faulted steps; a miss at tick k is
    the schedule's when measurement k - 1 or its command was taken away (a delay of n
    periods: n ticks more); duplicates, babble and faults on other messages take nothing."""
    schedule = FaultSchedule((
        FaultEntry(kind=FaultKind.DROP, start_s=0.0, params=(("every", 5), ("target", "command"))),
        FaultEntry(kind=FaultKind.CORRUPT_CRC, start_s=0.0, params=(("every", 4),
                                                       ("target", "measurement"))),
        FaultEntry(kind=FaultKind.DELAY, start_s=0.0, params=(("periods", 2), ("every", 1),
                                                 ("target", "command"))),
        FaultEntry(kind=FaultKind.DUPLICATE, start_s=0.0,
                   params=(("every", 3), ("target", "command"))),
        FaultEntry(kind=FaultKind.DROP, start_s=0.0, params=(("every", 2),
                                                ("target", "FirmwareHeartbeat"))),
    ))
    nodes = {"firmware": {"entries": [{"index": 0, "steps": [4, 9]},
                                      {"index": 2, "steps": [20]},
                                      {"index": 3, "steps": [30]},
                                      {"index": 4, "steps": [40]}]},
             "plant": {"entries": [{"index": 1, "steps": [12]}]}}
    assert scheduled_miss_ticks(schedule, nodes) == {5, 10, 13, 21, 22, 23}
    assert scheduled_miss_ticks(schedule, {}) == set()
