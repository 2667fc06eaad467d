"""Real-time hygiene (hil.runtime.rt) and the pacer's adaptive spin margin."""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hil.runtime.rt import RtSettings, apply_rt, gc_paused
from hil.timing.pacer import Pacer

REALTIME = Path(__file__).resolve().parents[2] / "bench_configs" / "paper_mpc_realtime.toml"

_CHILD = """
import json, os, sys
from hil.runtime.rt import RtSettings, apply_rt
if sys.argv[1] == "drop":
    os.setgid(65534); os.setuid(65534)
r = apply_rt(RtSettings(priority=10, lock_memory=True))
print(json.dumps({"report": r.as_dict(), "policy": os.sched_getscheduler(0)}))
"""


def _child(mode: str) -> dict[str, object]:
    out = subprocess.run([sys.executable, "-c", _CHILD, mode], capture_output=True, text=True,
                         check=True, timeout=60)
    return json.loads(out.stdout)


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to grant SCHED_FIFO")
def test_priority_applied_as_root() -> None:
    res = _child("keep")
    report = res["report"]
    assert isinstance(report, dict)
    assert report["applied"]["priority"] == 10
    assert res["policy"] == os.SCHED_FIFO
    assert report["applied"]["timer_slack_ns"] == 1


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to become an unprivileged user")
def test_unprivileged_user_runs_with_a_reason_not_a_failure() -> None:
    res = _child("drop")
    report = res["report"]
    assert isinstance(report, dict)
    assert "not permitted" in report["refused"]["priority"]
    assert res["policy"] == os.SCHED_OTHER
    assert report["applied"]["timer_slack_ns"] == 1  # permitted to everyone


def test_settings_validated() -> None:
    with pytest.raises(ValueError, match="priority"):
        RtSettings(priority=100)
    with pytest.raises(ValueError, match="cpus"):
        RtSettings(cpus=(-1,))


def test_gc_paused_restores_the_collector() -> None:
    assert gc.isenabled()
    with gc_paused():
        assert not gc.isenabled()
        assert gc.get_freeze_count() > 0
    assert gc.isenabled()
    assert gc.get_freeze_count() == 0
    assert apply_rt(RtSettings()).applied["gc_freeze"] is True


class _FakeTime:
    """A clock and a poll that oversleeps by a fixed amount (deterministic)."""

    def __init__(self, oversleep: float) -> None:
        self.t = 0.0
        self.oversleep = oversleep

    def clock(self) -> float:
        self.t += 1e-7  # each clock read costs 0.1 µs
        return self.t

    def poll(self, timeout: float) -> None:
        if timeout > 0.0:
            self.t += timeout + self.oversleep


@pytest.mark.parametrize("oversleep", [5e-6, 50e-6, 150e-6])
def test_adaptive_margin_follows_the_oversleep(oversleep: float) -> None:
    ft = _FakeTime(oversleep)
    pacer = Pacer(1e-3, clock=ft.clock, adaptive=True)
    pacer.start(0.0)
    late = [pacer.wait(k, ft.poll) for k in range(1, 200)]
    # margin = 1.5 x the peak oversleep + 10 µs, within [20 µs, 300 µs]
    assert pacer.spin == pytest.approx(min(300e-6, max(20e-6, 1.5 * oversleep + 10e-6)),
                                       rel=0.05)
    # once the margin covers the oversleep, each tick is met within a few clock reads
    assert max(late[5:]) < 1e-6


def test_fixed_margin_is_unchanged() -> None:
    ft = _FakeTime(50e-6)
    pacer = Pacer(1e-3, clock=ft.clock)
    pacer.start(0.0)
    for k in range(1, 50):
        pacer.wait(k, ft.poll)
    assert pacer.spin == 300e-6


def test_bench_reports_the_hygiene_of_both_nodes(tmp_path: Path, fresh_hub: str) -> None:
    """``hil bench --rt-priority`` reaches both node processes; timing.json says what each
    got (applied as root, refused with a reason otherwise: never a failed run)."""
    out = tmp_path / "rt"
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli.main", "bench", str(REALTIME), "--mode", "realtime",
         "--duration", "0.005", "--time-scale", "400", "--rt-priority", "5",
         "-i", "remote", "-c", fresh_hub, "--out", str(out), "--no-progress"],
        capture_output=True, text=True, timeout=240, check=False)
    assert (out / "timing.json").exists(), proc.stderr
    rt = json.loads((out / "timing.json").read_text())["rt"]
    for role in ("plant", "firmware"):
        if os.geteuid() == 0:
            assert rt[role]["applied"]["priority"] == 5
            assert rt[role]["applied"]["policy"] == "fifo"
        else:
            assert "not permitted" in rt[role]["refused"]["priority"]


def test_rt_priority_out_of_range_is_a_usage_error(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli.main", "bench", str(REALTIME), "--rt-priority", "120",
         "--out", str(tmp_path / "x")], capture_output=True, text=True, timeout=120,
        check=False)
    assert proc.returncode == 2
    assert "rt_priority must be 0..99" in proc.stderr
    assert "Traceback" not in proc.stderr


_WRITER_PROBE = """
import json, os, sys
from hil.runtime.rt import RtSettings, apply_rt, normal_priority
from hil.store.records import BackgroundWriter
report = apply_rt(RtSettings(priority=5))
seen = []
writer = BackgroundWriter("probe", on_start=normal_priority)
writer.submit(lambda: seen.append(os.sched_getscheduler(0)))
writer.wait()
print(json.dumps({"loop": os.sched_getscheduler(0), "writer": seen[0],
                  "switch": sys.getswitchinterval(), "applied": report.applied}))
"""


def test_a_real_time_node_writes_on_a_normal_priority_thread() -> None:
    """The loop at SCHED_FIFO (as root), its table writer back at SCHED_OTHER: at equal FIFO
    priority on the loop's CPU the writer would hold the CPU until each write ends; and the
    switch interval at 200 µs, so a writer holding the GIL gives it up within that."""
    proc = subprocess.run([sys.executable, "-c", _WRITER_PROBE], capture_output=True,
                          text=True, timeout=60, check=True)
    got = json.loads(proc.stdout)
    assert got["loop"] == (os.SCHED_FIFO if os.geteuid() == 0 else os.SCHED_OTHER)
    assert got["writer"] == os.SCHED_OTHER
    assert got["switch"] == pytest.approx(2e-4)
    assert got["applied"]["switch_interval_s"] == pytest.approx(2e-4)
