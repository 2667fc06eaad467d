"""kill -9 of the `hil bench` process itself: the outputs can still be had, and say so.

The nodes stream their tables into ``OUT/nodes``; the killed orchestrator leaves no
metrics, timing or trace. The next run into that ``--out`` is refused (exit 2) naming
``hil bench --recover OUT``, and leaves the folder as it was; ``hil bench --recover OUT``
assembles metrics, timing and trace from the node files with ``ended_by = "killed"``
(``completed`` and ``passed`` false, exit 3) and gives the 64 MiB space reserve back;
``hil report`` of a killed folder does the same before drawing its page.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from typing import TYPE_CHECKING

import numpy as np
import pytest

if TYPE_CHECKING:
    from pathlib import Path

HIL = [sys.executable, "-m", "hil.cli.main"]


def _kill_mid_run(config: Path, out: Path) -> None:
    proc = subprocess.Popen([*HIL, "bench", str(config), "--out", str(out), "--no-progress",
                             "--no-plots"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    rows = out / "nodes" / "plant_rows.f64"
    deadline = time.monotonic() + 400
    # some steps streamed (the plant flushes every few thousand steps or 0.5 s)
    while time.monotonic() < deadline and proc.poll() is None and (
            not rows.exists() or rows.stat().st_size < 8 * 1000):
        time.sleep(0.1)
    assert proc.poll() is None, "the run ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    # its nodes lose the hub it embedded and end on their own (exit 3): their last status
    # files say how they ended
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not all(
            _ended(out / "nodes" / f"{n}_status.json") for n in ("plant", "firmware")):
        time.sleep(0.2)
    time.sleep(1.0)


def _ended(path: Path) -> bool:
    try:
        return json.loads(path.read_text())["ended_by"] is not None
    except (OSError, ValueError, KeyError):
        return False


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_killed_bench_is_recovered_and_its_folder_protected(short_config,
                                                              tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    config = short_config("paper_mpc_position_designed", duration=0.5, load_at=0.3)
    out = tmp_path / "out"
    _kill_mid_run(config, out)
    assert not (out / "timing.json").exists()
    assert json.loads((out / "manifest.json").read_text())["ended_by"] is None

    before = sorted(p.name for p in out.rglob("*"))
    again = subprocess.run([*HIL, "bench", str(config), "--out", str(out), "--no-progress"],
                           capture_output=True, text=True, timeout=300, check=False)
    assert again.returncode == 2, again.stderr
    assert f"hil bench --recover {out}" in again.stderr
    assert sorted(p.name for p in out.rglob("*")) == before  # as it found it

    rec = subprocess.run([*HIL, "bench", "--recover", str(out)], capture_output=True,
                         text=True, timeout=300, check=False)
    assert rec.returncode == 3, rec.stderr
    assert "killed" in rec.stderr
    timing = json.loads((out / "timing.json").read_text())
    metrics = json.loads((out / "metrics.json").read_text())
    manifest = json.loads((out / "manifest.json").read_text())
    assert timing["ended_by"] == manifest["ended_by"] == "killed"
    assert timing["completed"] is False
    assert timing["passed"] is False
    steps = metrics["steps"]
    assert 0 < steps < manifest["steps_planned"]
    with np.load(out / "trace.npz") as trace:
        assert trace["t"].size == steps
    assert not (out / ".hil.reserve").exists()
    assert not (out / ".hil.lock").exists()
    # recovered: a second --recover has nothing to do, and the folder takes new runs
    assert subprocess.run([*HIL, "bench", "--recover", str(out)], capture_output=True,
                          timeout=120, check=False).returncode == 2


@pytest.mark.timeout(300)
@pytest.mark.parametrize("existing", [False, True])
def test_a_run_refused_by_the_arming_interlock_leaves_out_as_it_found_it(
        short_config, tmp_path: Path, existing: bool) -> None:  # type: ignore[no-untyped-def]
    config = short_config("paper_mpc_position_designed")
    out = tmp_path / "out"
    if existing:
        out.mkdir()
        (out / "notes.txt").write_text("mine", encoding="utf-8")
    proc = subprocess.run([*HIL, "bench", str(config), "--out", str(out), "--no-progress",
                           "-i", "pcan", "-c", "PCAN_USBBUS1"],
                          capture_output=True, text=True, timeout=240, check=False)
    assert proc.returncode == 2, proc.stderr
    assert "--arm" in proc.stderr
    if existing:
        assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    else:
        assert not out.exists()
