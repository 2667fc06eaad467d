"""`hil bench --log` in every python-can writer format, read back and decoded with the DBC."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import can
import cantools
import pytest
from cantools.autosar.end_to_end import compute_profile2_crc, compute_profile5_crc

from hil.config import BenchConfig
from hil.link.catalogue import default_dbc_path
from hil.link.codec import Codec
from hil.link.e2e import E2eProfile2, E2eProfile5
from hil.link.recording import FORMATS
from tests.runkey import run_key

HIL = [sys.executable, "-m", "hil.cli.main"]
ROOT = Path(__file__).resolve().parents[2]
FOC = ROOT / "bench_configs" / "paper_foc.toml"
DURATION = 0.004
"""s: 40 FOC periods, each with measurement and command, plus heartbeats and 4 telemetry
groups: every frame kind is in the recording."""


def _hil(*args: str, timeout: float = 240.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*HIL, *args], capture_output=True, text=True, timeout=timeout,
                          check=False)


@pytest.mark.timeout(300)
@pytest.mark.parametrize("suffix", sorted(FORMATS))
def test_bench_recording_in_every_format(suffix: str, tmp_path: Path) -> None:
    if suffix == ".mf4" and importlib.util.find_spec("asammdf") is None:
        pytest.fail("asammdf is part of the dev install ('.[dev]' pulls the mf4 extra)")
    out = tmp_path / "run"
    log = tmp_path / f"bus{suffix}"
    proc = _hil("bench", str(FOC), "--duration", str(DURATION), "--out", str(out),
                "--no-progress", "--log", str(log))
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert (out / "timing.json").is_file()
    db = cantools.database.load_file(str(default_dbc_path()))
    codec = Codec(node_id=1)
    key = run_key(out)  # the run's E2E key: the DataID is CAN id ^ key (profile 2: + key)
    profiles = {**codec.e2e, **codec.motion.e2e}
    names: Counter[str] = Counter()
    meas_stamps = []
    for msg in can.LogReader(str(log)):
        name = codec.names[msg.arbitration_id]
        data, fid = bytes(msg.data), msg.arbitration_id
        db.decode_message(fid, data)  # every frame decodes
        # and every protected frame checks with cantools' own AUTOSAR helpers and the key
        if isinstance(profiles.get(name), E2eProfile5):
            assert compute_profile5_crc(data, fid ^ key) == data[0] | data[1] << 8, name
        elif isinstance(profiles.get(name), E2eProfile2):
            assert compute_profile2_crc(data, (fid + (data[1] & 0x0F) + key) % 256) \
                == data[0], name
        names[name] += 1
        if name == "Measurement":
            meas_stamps.append(msg.timestamp)
    expected = {k: v for k, v in metrics["bus"]["frames"].items() if v}
    assert dict(names) == expected
    # simulated time (lockstep default): measurement k at k x the control period
    period = BenchConfig.from_toml(FOC).control_period
    assert len(meas_stamps) == metrics["steps"]
    for k, stamp in enumerate(meas_stamps):
        # formats store µs (asc, trc, log) or ns: 1 µs is the coarsest resolution
        assert stamp == pytest.approx(k * period, abs=1.01e-6), k


def test_wall_clock_recording_spans_the_run(tmp_path: Path) -> None:
    log = tmp_path / "bus.log"
    proc = _hil("bench", str(FOC), "--duration", str(DURATION), "--out", str(tmp_path / "r"),
                "--no-progress", "--log", str(log), "--log-time", "wall")
    assert proc.returncode == 0, proc.stderr
    stamps = [m.timestamp for m in can.LogReader(str(log))]
    # POSIX wall time of this year, not simulated seconds from 0
    assert min(stamps) > 1.6e9
    assert stamps == sorted(stamps)


def test_unknown_log_suffix_is_refused_before_anything_starts(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = _hil("bench", str(FOC), "--duration", str(DURATION), "--out", str(out),
                "--log", str(tmp_path / "x.xyz"))
    assert proc.returncode == 2
    assert "unknown recording format '.xyz'" in proc.stderr
    assert ".blf" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()  # refused before the output directory, hub or nodes
