"""A second python-can client on the bench's hub replays another run's recording at ~1 kHz.

The recording (``hil bench --log``, :func:`recorded_lockstep`: 20 ms of the paper cycle with
a load step at 12 ms) carries valid CRCs and every counter value, but under the E2E key of
*its* run (:mod:`hil.link.e2e`: ``hil bench`` draws one per run and folds it into every
DataID). Replayed into another run for the whole run, every replayed frame fails its E2E
check at the node it reaches (counted corrupt, not explained by any fault schedule), so the
run exits 1 on its checks, never 3, and nothing else happens: the firmware steps once per
plant step, no counter is adopted, no measurement is answered twice.

Lockstep: into a run of the recording's own configuration (the replayed frames carry the
same signals as the live ones, only their CRC differs) and into a run of another
configuration (50 ms, load step at 30 ms), the attacked trace equals the offline twin's
bit for bit: the replay cost nothing at all. The same-run repeat mechanism
(``FrameReceiver.repeated``, ``answers_repeated``) is left for a live re-send within a run
(docs/guide/link-integrity.md); here it never fires.

Real time (bounds that do not depend on the host's speed): step counts are exact; the
position error and the current peak are compared with the offline twin of the same config
(a real-time run at a time scale that leaves the firmware 200x its compute time per period
misses no deadline). 1.2x on the RMS position error and 0.5 A on the current peak: the
room a late command can take (one stale vector lasts 25 us: di = u_dc / (3 l_q) * T_s <
0.5 A).

The keys of two runs are equal with probability 2^-16; the test says so when it happens.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from typing import TYPE_CHECKING, Any

import can
import numpy as np
import pytest
from tomltext import set_keys

from hil.link.codec import GATE_COMMAND, MEASUREMENT, PWM_COMMAND, Codec
from hil.link.hub import EmbeddedHub

if TYPE_CHECKING:
    from pathlib import Path

HIL = [sys.executable, "-m", "hil.cli.main"]
REPLAY_HZ = 1000.0
LIVE_SLACK = 8
"""Replayed frames sent before the last live measurement the replayer heard that a node may
not have read yet when the run ended (the hub's queue to each node; the STOP follows)."""


def _recorded_frames(log: Path) -> list[can.Message]:
    """The live streams of the recording (measurements and commands) the replayer sends."""
    codec = Codec()
    ids = {codec.frame_ids[n] for n in (MEASUREMENT, GATE_COMMAND, PWM_COMMAND)}
    frames = [m for m in can.LogReader(str(log)) if m.arbitration_id in ids
              and not m.is_error_frame]
    assert len(frames) > 1000
    return frames


class _Replayer(threading.Thread):
    """Sends the recorded frames round and round at ``rate_hz`` until stopped; counts what
    it had sent when it last heard a live measurement (``sent_live``: frames a node alive
    since received)."""

    def __init__(self, channel: str, frames: list[can.Message], rate_hz: float) -> None:
        super().__init__(daemon=True)
        self.rate_hz = rate_hz
        self.bus = can.Bus(interface="remote", channel=channel, ignore_config=True)
        self.frames = frames
        self.sent = 0
        self.sent_live = 0
        self.meas_id = Codec().frame_ids[MEASUREMENT]
        self.halt = threading.Event()

    def _drain(self) -> None:
        while (msg := self.bus.recv(0.0)) is not None:
            if msg.arbitration_id == self.meas_id:
                self.sent_live = self.sent

    def run(self) -> None:
        period = 1.0 / self.rate_hz
        nxt = time.perf_counter()
        i = 0
        while not self.halt.is_set():
            msg = self.frames[i % len(self.frames)]
            self.bus.send(can.Message(arbitration_id=msg.arbitration_id, data=msg.data,
                                      is_extended_id=False, is_fd=msg.is_fd))
            self.sent += 1
            i += 1
            self._drain()
            nxt += period
            delay = nxt - time.perf_counter()
            if delay > 0:
                self.halt.wait(delay)
            else:
                nxt = time.perf_counter()  # behind (a loaded host): keep ~1 kHz, no burst

    def stop(self) -> None:
        self.halt.set()
        self.join(10.0)
        self.bus.shutdown()


def _attacked(config: Path, out: Path, frames: list[can.Message], mode: str,
              ) -> tuple[subprocess.CompletedProcess[str], _Replayer]:
    with EmbeddedHub() as hub:
        proc = subprocess.Popen(
            [*HIL, "bench", str(config), "--mode", mode, "--out", str(out), "--no-progress",
             "--no-plots", "-i", "remote", "-c", hub.channel],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        replayer = _Replayer(hub.channel, frames, REPLAY_HZ)
        # from the run's first measurement on, as before the key: the key, not the timing,
        # is what now rejects every replayed frame
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:
            msg = replayer.bus.recv(0.2)
            if msg is not None and msg.arbitration_id == replayer.meas_id:
                break
        replayer.start()
        try:
            stdout, stderr = proc.communicate(timeout=600)
        finally:
            replayer.stop()
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr), replayer


def _clean(config: Path, out: Path) -> tuple[dict, np.lib.npyio.NpzFile]:  # type: ignore[type-arg]
    proc = subprocess.run([*HIL, "simulate", str(config), "--out", str(out), "--no-progress"],
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr
    return json.loads((out / "metrics.json").read_text()), np.load(out / "trace.npz")


def _peak_idq(trace) -> float:  # type: ignore[no-untyped-def]
    return float(np.max(np.hypot(trace["i_d"], trace["i_q"])))


def _key(run: Path) -> int:
    key = json.loads((run / "manifest.json").read_text())["e2e_key"]
    assert isinstance(key, int)
    return key


def _check(out: Path, clean_out: Path, config: Path, proc, replayer: _Replayer,  # type: ignore[no-untyped-def]
           *, recorded_key: int) -> tuple[dict[str, Any], dict[str, Any], Any]:
    assert proc.returncode == 1, proc.stderr  # the checks failed (foreign frames), not 3
    key = _key(out)
    assert key != recorded_key, f"both runs drew E2E key {key} (probability 2^-16)"
    timing = json.loads((out / "timing.json").read_text())
    status = json.loads((out / "nodes" / "firmware_status.json").read_text())
    clean_metrics, clean_trace = _clean(config, clean_out)
    steps = clean_metrics["steps"]
    assert replayer.sent > 200, replayer.sent  # ~1 kHz for the whole run
    # the firmware stepped once per plant step: its clock never moved
    assert timing["cycles"] == steps
    assert status["steps"] == steps
    link = status["link"]
    assert (link["gaps"], link["resyncs"]) == (0, 0), link
    # every replayed frame failed its E2E check where it arrived (measurements at the
    # firmware, commands at the plant): counted corrupt, unexplained; none passed to be
    # judged by its counter
    unexplained = timing["unexplained"]
    assert (unexplained["duplicate"], unexplained["out_of_order"]) == (0, 0), unexplained
    assert replayer.sent_live - LIVE_SLACK <= unexplained["corrupt"] <= replayer.sent, (
        unexplained, replayer.sent_live, replayer.sent)
    assert timing["frames_corrupt"] == unexplained["corrupt"]
    assert (link["duplicate"], link["out_of_order"]) == (0, 0), link
    assert status["answers_repeated"] == 0, status
    assert status["measurement_conflicts"] == 0, status
    assert not timing["passed"]
    assert timing["completed"]
    assert any("frames corrupt" in v for v in timing["violations"]), timing["violations"]
    return timing, clean_metrics, clean_trace


def _lockstep(config: Path, log: Path, tmp_path: Path) -> None:
    proc, replayer = _attacked(config, tmp_path / "attacked", _recorded_frames(log), "lockstep")
    _, clean_metrics, clean_trace = _check(tmp_path / "attacked", tmp_path / "clean", config,
                                           proc, replayer, recorded_key=_key(log.parent))
    # the replay cost nothing at all: the lockstep trace is the offline twin's, bit for bit
    metrics = json.loads((tmp_path / "attacked" / "metrics.json").read_text())
    assert metrics["position_error_rms_rad"] == clean_metrics["position_error_rms_rad"]
    with clean_trace, np.load(tmp_path / "attacked" / "trace.npz") as trace:
        assert sorted(trace.files) == sorted(clean_trace.files)
        for name in trace.files:
            np.testing.assert_array_equal(trace[name], clean_trace[name], err_msg=name)


@pytest.mark.slow
@pytest.mark.serial
@pytest.mark.timeout(900)
def test_a_1khz_replay_of_another_config_costs_a_lockstep_run_nothing(
        recorded_lockstep, short_config, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    _, log = recorded_lockstep
    config = short_config("paper_mpc_position_designed", duration=0.05, load_at=0.03)
    _lockstep(config, log, tmp_path)


@pytest.mark.slow
@pytest.mark.serial
@pytest.mark.timeout(900)
def test_a_1khz_replay_of_the_same_config_costs_a_lockstep_run_nothing(
        recorded_lockstep, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    config, log = recorded_lockstep
    _lockstep(config, log, tmp_path)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_replay_on_the_bus_cannot_move_a_real_time_run(
        recorded_lockstep, short_config, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    _, log = recorded_lockstep
    frames = _recorded_frames(log)
    config = short_config("paper_mpc_realtime", duration=0.004)
    # 100 ms of wall time per 25 us period: twice the p99 latency measured with 7 sessions
    # on this 2-core host (load 13: 14 ms p50, 50 ms p99 at 5 ms per period), so the
    # firmware answers every measurement in time and the run has its twin's physics
    text = set_keys(config.read_text(encoding="utf-8"), "timing", {
        "time_scale": "4000.0", "max_tracking_ratio": "1000.0",
        "max_latency_p99_period_ratio": "1000.0", "max_deadline_miss_ratio": "1.0"})
    config.write_text(text, encoding="utf-8")
    proc, replayer = _attacked(config, tmp_path / "attacked", frames, "realtime")
    _, clean_metrics, clean_trace = _check(tmp_path / "attacked", tmp_path / "clean", config,
                                           proc, replayer, recorded_key=_key(log.parent))
    # the tracking and the currents stay where the clean run has them
    metrics = json.loads((tmp_path / "attacked" / "metrics.json").read_text())
    assert metrics["position_error_rms_rad"] <= 1.2 * clean_metrics["position_error_rms_rad"]
    with clean_trace, np.load(tmp_path / "attacked" / "trace.npz") as trace:
        assert abs(_peak_idq(trace) - _peak_idq(clean_trace)) <= 0.5
