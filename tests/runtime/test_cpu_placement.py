"""``[timing] cpu_placement = "auto"`` (shipped in paper_mpc_realtime.toml) reaches the real
node processes of ``hil bench``: the kernel's own ``Cpus_allowed_list`` of the plant shows
the last CPU alone and the firmware's the others, and the bench's own monitor and its
embedded hub keep to the firmware's CPUs (they relay every frame; on the plant's CPU they
would wait behind its real-time loop); and a hygiene step the OS refuses
(SCHED_FIFO without CAP_SYS_NICE) is said once for both nodes, never a failed run."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

REALTIME = Path(__file__).resolve().parents[2] / "bench_configs" / "paper_mpc_realtime.toml"
CPUS = sorted(os.sched_getaffinity(0))


def _cpu_list(text: str) -> set[int]:
    """``0-2,5`` -> {0, 1, 2, 5} (proc(5) ``Cpus_allowed_list``)."""
    out: set[int] = set()
    for part in text.strip().split(","):
        lo, _, hi = part.partition("-")
        out.update(range(int(lo), int(hi or lo) + 1))
    return out


def _allowed(status: str) -> set[int] | None:
    allowed = next((line.split(":", 1)[1] for line in status.splitlines()
                    if line.startswith("Cpus_allowed_list:")), None)
    return None if allowed is None else _cpu_list(allowed)


def _node_cpus(bench_pid: int) -> dict[str, set[int]]:
    """The allowed CPUs of ``bench_pid``'s children that are a plant or a firmware node or
    the embedded hub, and of every thread of ``bench_pid`` itself (``"monitor"``, once all
    its threads agree)."""
    found: dict[str, set[int]] = {}
    try:
        own = {frozenset(_allowed((task / "status").read_text()) or ())
               for task in Path(f"/proc/{bench_pid}/task").iterdir()}
        if len(own) == 1:
            found["monitor"] = set(next(iter(own)))
    except OSError:
        return found
    try:
        children = [int(c) for task in Path(f"/proc/{bench_pid}/task").iterdir()
                    for c in (task / "children").read_text().split()]
    except OSError:
        return found
    for pid in children:
        try:
            args = Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
            status = Path(f"/proc/{pid}/status").read_text()
        except OSError:
            continue
        role = next((r for r in ("plant", "firmware") if r in args),
                    "hub" if "hil.link.hub_server" in args else None)
        allowed = _allowed(status)
        if role is not None and allowed is not None:
            found[role] = allowed
    return found


@pytest.mark.skipif(len(CPUS) < 2, reason="placement needs 2 CPUs in this process's affinity")
def test_auto_placement_pins_plant_and_firmware_apart(tmp_path: Path) -> None:
    out = tmp_path / "rt"
    # 0.01 s simulated at time_scale 400: 400 ticks of 10 ms, 4 s of wall time to look in;
    # the embedded hub (no -i/-c), the bench's own
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil.cli.main", "bench", str(REALTIME), "--mode", "realtime",
         "--duration", "0.01", "--time-scale", "400",
         "--out", str(out), "--no-progress", "--no-plots"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    seen: dict[str, set[int]] = {}
    others = set(CPUS[:-1])
    want = {"plant": {CPUS[-1]}, "firmware": others, "hub": others, "monitor": others}
    try:
        while proc.poll() is None and seen != want:
            seen.update(_node_cpus(proc.pid))  # each node narrows itself at its loop's start
            time.sleep(0.05)
    finally:
        _, err = proc.communicate(timeout=240)
    assert seen == want, err
    rt = json.loads((out / "timing.json").read_text())["rt"]
    assert rt["plant"]["applied"]["cpus"] == [CPUS[-1]]
    assert rt["firmware"]["applied"]["cpus"] == CPUS[:-1]
    assert rt["bench"]["applied"] == {"cpus": CPUS[:-1], "pinned": ["hub", "monitor"]}


@pytest.mark.skipif(os.geteuid() != 0 or shutil.which("capsh") is None,
                    reason="drops CAP_SYS_NICE with capsh, as root")
def test_refused_priority_is_said_once_and_the_run_goes_on(tmp_path: Path,
                                                           fresh_hub: str) -> None:
    out = tmp_path / "rt"
    cmd = [sys.executable, "-m", "hil.cli.main", "bench", str(REALTIME), "--mode", "realtime",
           "--duration", "0.005", "--time-scale", "400", "-i", "remote", "-c", fresh_hub,
           "--out", str(out), "--no-progress", "--no-plots"]
    proc = subprocess.run(["capsh", "--drop=cap_sys_nice", "--", "-c",
                           " ".join(f"'{a}'" for a in cmd)],
                          capture_output=True, text=True, timeout=240, check=False)
    assert proc.returncode in (0, 1), proc.stderr  # 1: a timing check, never the hygiene
    said = [line for line in proc.stdout.splitlines() if "hygiene" in line]
    assert said == ["real-time hygiene: priority refused to plant and firmware: SCHED_FIFO 80 "
                    "not permitted (needs root or CAP_SYS_NICE); running at normal priority"]
    rt = json.loads((out / "timing.json").read_text())["rt"]
    assert "priority" not in rt["plant"]["applied"]
