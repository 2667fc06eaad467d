"""Nothing lost, ever: however a bench run ends (a node or the hub killed outright, a signal,
a full disk), every process stops within 2 s, the exit code says why (docs/design/spec.md §5) and
the run
folder holds readable outputs of the steps completed. Real processes, the embedded hub."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest
from watchdog_rule import expected_trip, plant_ticks

HIL = [sys.executable, "-m", "hil.cli.main"]
STOP_BOUND_S = 2.0
"""Every process of a run stops within this of what ended it (the issue's bound)."""


class Bench:
    """A `hil bench` run in the background, its stderr in a file."""

    def __init__(self, args: list[str], err: Path, *, via_shell: bool = False) -> None:
        cmd = [*HIL, "bench", *args]
        self.err = err
        self.shell: subprocess.Popen[str] | None = None
        self.proc: subprocess.Popen[str] | None = None
        if via_shell:
            # as a script starts it: `hil bench ... &` in a non-interactive shell, which
            # starts background jobs with SIGINT ignored
            quoted = " ".join(f"'{c}'" for c in cmd)
            self.shell = subprocess.Popen(
                ["sh", "-c", f"{quoted} 2>'{err}' >/dev/null & echo $!; wait $!; echo rc=$?"],
                stdout=subprocess.PIPE, text=True, start_new_session=True)
            assert self.shell.stdout is not None
            self.pid = int(self.shell.stdout.readline())
        else:
            with err.open("w") as handle:
                self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=handle,
                                             text=True, start_new_session=True)
            self.pid = self.proc.pid

    @property
    def stderr(self) -> str:
        return self.err.read_text(errors="replace") if self.err.exists() else ""

    def wait_started(self, timeout: float = 240.0) -> None:
        deadline = time.monotonic() + timeout
        while "nodes running" not in self.stderr:
            assert time.monotonic() < deadline, self.stderr
            assert _alive(self.pid), self.stderr
            time.sleep(0.1)

    def children(self) -> dict[str, int]:
        """Node and hub processes of the bench: {"plant"|"firmware"|"hub": pid}."""
        found: dict[str, int] = {}
        try:
            text = Path(f"/proc/{self.pid}/task/{self.pid}/children").read_text()
        except OSError:
            return found
        for pid in (int(p) for p in text.split()):
            with contextlib.suppress(OSError):
                words = [w.decode() for w in
                         Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")]
                if "hil.link.hub_server" in words:
                    found["hub"] = pid
                for name in ("plant", "firmware"):
                    if name in words:
                        found[name] = pid
        return found

    def wait(self, timeout: float = 240.0) -> int:
        if self.proc is not None:
            return self.proc.wait(timeout)
        assert self.shell is not None
        assert self.shell.stdout is not None
        rest = self.shell.stdout.read()
        self.shell.wait(timeout)
        return int(rest.strip().rsplit("rc=", 1)[1])


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _wait_gone(pids: list[int], timeout: float) -> float:
    """Seconds until every pid has ended (at most ``timeout``)."""
    start = time.monotonic()
    while any(_alive(p) for p in pids) and time.monotonic() - start < timeout:
        time.sleep(0.02)
    return time.monotonic() - start


def _outputs(out: Path) -> tuple[dict, dict, dict]:  # type: ignore[type-arg]
    metrics = json.loads((out / "metrics.json").read_text())
    timing = json.loads((out / "timing.json").read_text())
    manifest = json.loads((out / "manifest.json").read_text())
    with np.load(out / "trace.npz") as trace:
        assert trace["t"].size == metrics["steps"]
        assert metrics["steps"] > 0
        assert np.all(np.diff(trace["t"]) > 0)
    with np.load(out / "samples.npz") as samples:
        assert samples["t"].size > 0
    assert manifest["ended_by"] == timing["ended_by"]
    assert manifest["steps_completed"] == metrics["steps"]
    # a run that did not complete its steps never passed, whatever its checks said
    finished = timing["ended_by"] == "completed"
    assert timing["completed"] is finished, timing["ended_by"]
    if not finished:
        assert timing["passed"] is False
        assert any(v.startswith("run not completed: " + timing["ended_by"])
                   for v in timing["violations"]), timing["violations"]
    assert manifest["seed"] == 1
    assert len(manifest["dbc_sha256"]) == 64
    assert not [p.name for p in out.rglob("*.tmp*")]  # atomic writes leave nothing behind
    assert not (out / ".hil.lock").exists()
    return metrics, timing, manifest


WATCHDOG_TICKS = 20
"""Real-time kill tests: 20 ticks of 25 ms (time scale 1000) = 0.5 s of wall time without a
command latches the safe state; on this shared 2-core machine stalls of 0.37 s were seen,
which the shipped 20 x 10 ms would take for a dead firmware."""


SAFE_HOLD_TICKS = 200
"""[safety] safe_hold_s = 5 ms (the default) of 25 us periods."""


@pytest.fixture
def realtime_config(tmp_path: Path, short_config) -> Path:  # type: ignore[no-untyped-def]
    """The shipped real-time config, long enough to be killed in the middle."""
    path: Path = short_config("paper_mpc_realtime", duration=2.0, load_at=0.5)
    text = path.read_text(encoding="utf-8")
    for old, new in (("time_scale = 400.0", "time_scale = 1000.0"),
                     ("watchdog_ticks = 20", f"watchdog_ticks = {WATCHDOG_TICKS}")):
        assert old in text
        text = text.replace(old, new)
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.timeout(400)
@pytest.mark.parametrize("victim", ["firmware", "plant", "hub"])
def test_kill_9_of_a_node_or_the_hub_ends_with_exit_3_and_outputs(
        victim: str, realtime_config: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    log = tmp_path / "bus.asc"
    bench = Bench([str(realtime_config), "--out", str(out), "--no-progress", "--log", str(log)],
                  tmp_path / "bench.err")
    bench.wait_started()
    time.sleep(1.5)  # ~60 control periods of 25 ms
    procs = bench.children()
    assert set(procs) == {"plant", "firmware", "hub"}, procs
    os.kill(procs[victim], signal.SIGKILL)
    stopped_in = _wait_gone(list(procs.values()), timeout=10.0)
    code = bench.wait()
    assert stopped_in <= STOP_BOUND_S, stopped_in
    assert code == 3, bench.stderr
    assert "Traceback" not in bench.stderr
    assert [line for line in bench.stderr.splitlines() if line.startswith("error:")]
    metrics, timing, _manifest = _outputs(out)
    assert timing["ended_by"] == ("transport_error" if victim == "hub" else "peer_lost")
    for name in ("plant", "firmware"):
        text = (out / "nodes" / f"{name}.log").read_text()
        assert "Traceback" not in text, (name, text)
    # the recording is finalised and readable, and carries the run's measurements
    frames = list(can.LogReader(str(log)))
    # cut off from the bus, the plant steps its safe state for safe_hold_s (5 ms = 200
    # periods) with nothing to send (tests/runtime/test_safe_state_realtime.py)
    on_bus = metrics["steps"] - (SAFE_HOLD_TICKS if victim == "hub" else 0)
    assert len(frames) > on_bus > 0
    if victim == "hub":
        with np.load(out / "trace.npz") as trace:
            assert np.all(trace["latch"][on_bus:] != 0)
            assert not np.any(trace["latch"][:on_bus])
    assert not any(_alive(p) for p in procs.values())  # no orphan
    if victim == "firmware":
        # the plant's watchdog saw the commands stop and latched the safe state: it held
        # the last command WATCHDOG_TICKS ticks after the last answer (20 x 25 ms of wall
        # time on a plant that kept time), and its trace runs up to that tick
        status = json.loads((out / "nodes" / "plant_status.json").read_text())
        trip = timing["watchdog_tripped_at_cycle"]
        assert trip is not None
        # 25 ms periods; a tick the machine held up counts for less (tests/watchdog_rule.py)
        assert trip == expected_trip(plant_ticks(out / "nodes"), status["last_answered"],
                                     WATCHDOG_TICKS, period=25e-3)
        assert trip - status["last_answered"] - 1 >= WATCHDOG_TICKS
        assert metrics["steps"] >= trip
        with np.load(out / "trace.npz") as trace:
            if "latch" in trace.files:  # the safe state applied as physics from the trip on
                assert np.all(trace["latch"][trip:] != 0)
                assert not np.any(trace["latch"][: status["last_answered"]])
            # steps the dead firmware has no record of: its columns are NaN
            assert np.isnan(trace["theta_ref"][-1])
            assert np.isfinite(trace["theta"][-1])


@pytest.mark.timeout(400)
@pytest.mark.parametrize(("signum", "code", "reason"), [
    (signal.SIGTERM, 143, "sigterm"), (signal.SIGHUP, 129, "sighup")])
def test_sigterm_and_sighup_keep_the_outputs(signum: int, code: int, reason: str,
                                              short_config, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path = short_config("paper_mpc_position_designed", duration=2.0, load_at=0.5)
    out = tmp_path / "run"
    log = tmp_path / "bus.blf"
    bench = Bench([str(path), "--out", str(out), "--no-progress", "--log", str(log)],
                  tmp_path / "bench.err")
    bench.wait_started()
    time.sleep(1.0)
    procs = bench.children()
    os.kill(bench.pid, signum)  # to the bench alone, as a service manager does
    stopped_in = _wait_gone(list(procs.values()), timeout=10.0)
    assert bench.wait() == code, bench.stderr
    assert stopped_in <= STOP_BOUND_S
    metrics, timing, _ = _outputs(out)
    assert timing["ended_by"] == reason
    assert 0 < metrics["steps"] < 80000
    assert len(list(can.LogReader(str(log)))) >= metrics["steps"]
    assert "Traceback" not in bench.stderr


@pytest.mark.timeout(400)
def test_background_bench_from_a_script_reacts_to_sigint_and_holds_its_out_dir(
        short_config, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path = short_config("paper_mpc_position_designed", duration=2.0, load_at=0.5)
    out = tmp_path / "run"
    bench = Bench([str(path), "--out", str(out), "--no-progress"], tmp_path / "bench.err",
                  via_shell=True)
    bench.wait_started()
    # a second run on the same folder is refused while the first holds it
    second = subprocess.run([*HIL, "simulate", str(path), "--out", str(out), "--no-progress"],
                            capture_output=True, text=True, timeout=120, check=False)
    assert second.returncode == 2, second.stderr
    assert f"pid {bench.pid}" in second.stderr
    assert "Traceback" not in second.stderr
    procs = bench.children()
    os.kill(bench.pid, signal.SIGINT)  # inherited as ignored: hil installs its handler
    stopped_in = _wait_gone(list(procs.values()), timeout=10.0)
    assert bench.wait() == 130, bench.stderr
    assert stopped_in <= STOP_BOUND_S
    _metrics, timing, _ = _outputs(out)
    assert timing["ended_by"] == "sigint"
    # the first run's files are intact (the refused one touched nothing)
    assert (out / "nodes" / "plant_rows.f64").stat().st_size > 0


@pytest.mark.timeout(300)
def test_stale_lock_is_taken_over(tmp_path: Path) -> None:
    root = Path(__file__).resolve().parents[2]
    out = tmp_path / "run"
    out.mkdir()
    (out / ".hil.lock").write_text("999999\n")  # a run that died without cleaning up
    proc = subprocess.run([*HIL, "simulate", "bench_configs/paper_foc.toml", "--out", str(out),
                           "--duration", "0.002", "--no-progress"], capture_output=True,
                          text=True, timeout=240, check=False, cwd=root)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((out / "manifest.json").read_text())["ended_by"] == "completed"
    assert not (out / ".hil.lock").exists()


def _mount_tmpfs(path: Path, options: str) -> bool:
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        return False
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)],
                          capture_output=True, check=False)
    return done.returncode == 0


@pytest.fixture
def mounts(tmp_path: Path):  # type: ignore[no-untyped-def]
    """Mount tiny tmpfs file systems under tmp_path (root only); unmounted afterwards."""
    mounted: list[Path] = []

    def mount(name: str, options: str) -> Path:
        path = tmp_path / name
        if not _mount_tmpfs(path, options):
            pytest.skip("needs root to mount a tmpfs")
        mounted.append(path)
        return path

    yield mount
    for path in mounted:
        subprocess.run(["umount", "-l", str(path)], check=False)


@pytest.mark.timeout(300)
def test_read_only_out_is_refused_before_the_run(mounts, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    root = Path(__file__).resolve().parents[2]
    ro = mounts("ro", "ro,size=1m")
    for sub in ("simulate", "bench"):
        proc = subprocess.run([*HIL, sub, "bench_configs/paper_foc.toml", "--out", str(ro),
                               "--no-progress"], capture_output=True, text=True, timeout=120,
                              check=False, cwd=root)
        assert proc.returncode == 2, proc.stderr
        assert "not writable" in proc.stderr
        assert "Traceback" not in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.timeout(400)
def test_disk_full_ends_with_exit_3_and_the_outputs_of_the_steps_done(
        mounts, short_config, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """A 6 MiB tmpfs as --out: the plant's 5 µs samples (240 bytes per 25 µs step) fill it
    after ~10 000 steps; the run ends as disk_full and the space the bench kept aside
    (half the free space) takes the outputs of the steps done."""
    path = short_config("paper_mpc_position_designed", duration=1.0, load_at=0.5)
    out = mounts("full", "size=6m")
    bench = Bench([str(path), "--out", str(out), "--no-progress"], tmp_path / "bench.err")
    code = bench.wait(timeout=380)
    assert code == 3, bench.stderr
    assert "Traceback" not in bench.stderr
    assert "disk_full" in bench.stderr
    metrics, timing, _ = _outputs(out)
    assert timing["ended_by"] == "disk_full"
    assert 0 < metrics["steps"] < 40000
