"""``hil bench`` orchestration: hub (when needed), firmware and plant processes, a passive
monitor that counts (and optionally records) every frame, and the merge of both logs
into the same metrics.json / trace.npz as the offline twin."""

from __future__ import annotations

import collections
import contextlib
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, ClassVar

import can

from hil.config import BenchMode, e2e_key_of
from hil.ending import (
    EXIT_SIGINT,
    EXIT_TRANSPORT,
    EndReason,
    RunInterrupted,
    ignore_signals,
    interrupt_reason,
)
from hil.faults.schedule import FaultKind
from hil.link.bus import shutdown_quietly, transport
from hil.link.codec import Codec
from hil.link.receiver import FrameReceiver
from hil.link.recording import LogTime, Recording
from hil.runtime.babble import BabbleNode
from hil.runtime.connect import open_armed_bus, settings_argument
from hil.runtime.rt import RtReport, bench_cpus, pin_process, write_report
from hil.store.records import NODE_FILES, PLANT_STATUS, hold_record_tail, read_status

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator
    from pathlib import Path

    from hil.config import BenchConfig, BusSettings
    from hil.link.receiver import LinkStats

logger = logging.getLogger(__name__)

EXIT_INTERRUPTED = EXIT_SIGINT


@dataclass(slots=True)
class BenchOutcome:
    """What a bench run left: the node tables, the monitor's view of the bus, how it ended."""

    interface: str
    channel: str
    transport_reason: str
    work: Path
    monitor: LinkStats
    loop_wall_s: float
    plant_exit: int | None
    firmware_exit: int | None
    ended_by: EndReason = EndReason.COMPLETED
    messages: list[str] = field(default_factory=list)
    seen_measurements: int = 0
    recorded_frames: int | None = None
    """Frames written to ``--log`` (None without one)."""
    babble: dict[str, Any] | None = None
    """What the flood node sent (real-time ``babble`` faults), as ``*_faults.json``."""

    @property
    def interrupted(self) -> bool:
        """A signal or the dashboard's quit key ended the run."""
        return self.ended_by in (EndReason.SIGINT, EndReason.SIGTERM, EndReason.SIGHUP,
                                 EndReason.QUIT)


def _child_command(sub: str, config_path: Path, out: Path, bus_args: list[str],
                   child_args: list[str], *, verbose: bool) -> list[str]:
    cmd = [sys.executable, "-m", "hil.cli.main"]
    if verbose:
        cmd.append("-v")
    return [*cmd, sub, str(config_path), "--out", str(out), *bus_args, *child_args]


class _Children:
    """Both node processes; stopped together (SIGINT, then SIGKILL after a grace time)."""

    def __init__(self) -> None:
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.stopped: set[str] = set()
        """Children this orchestrator interrupted or killed (their exit code is ours)."""
        self.tails: dict[str, collections.deque[str]] = {}
        self.readers: dict[str, threading.Thread] = {}

    def start(self, name: str, cmd: list[str], log: Path) -> None:
        """Start a node; its output goes to ``log`` through this process, which keeps the
        last lines too (a node on a full disk cannot write its own log)."""
        logger.debug("starting %s: %s", name, " ".join(cmd))
        # a session of its own, as the hub's: Ctrl-C in a terminal signals the terminal's
        # foreground group, and a node that took it itself could end before this process
        # saw its own and read as a lost peer (exit 3); this process stops the nodes
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)
        self.procs[name] = proc
        self.tails[name] = collections.deque(maxlen=40)
        reader = threading.Thread(target=self._pump, args=(proc, log, self.tails[name]),
                                  name=f"{name}-log", daemon=True)
        reader.start()
        self.readers[name] = reader

    @staticmethod
    def _pump(proc: subprocess.Popen[bytes], log: Path,
              tail: collections.deque[str]) -> None:
        assert proc.stdout is not None
        handle = None
        with contextlib.suppress(OSError):
            handle = log.open("wb")
        for line in proc.stdout:
            tail.append(line.decode("utf-8", errors="replace").rstrip())
            if handle is not None:
                try:
                    handle.write(line)
                    handle.flush()
                except OSError:  # the disk is full: the tail in memory still has it
                    handle = None
        if handle is not None:
            with contextlib.suppress(OSError):
                handle.close()

    def tail(self, name: str, lines: int = 8) -> str:
        """The last lines a node wrote (all of them once it has ended; a node still
        running is not waited for)."""
        reader, proc = self.readers.get(name), self.procs.get(name)
        if reader is not None and proc is not None and proc.poll() is not None:
            reader.join(timeout=0.5)
        return "\n".join(list(self.tails.get(name, ()))[-lines:])

    def interrupt(self) -> None:
        for name, proc in self.procs.items():
            if proc.poll() is None:
                self.stopped.add(name)
                with contextlib.suppress(ProcessLookupError):
                    proc.send_signal(signal.SIGINT)

    def wait_all(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for every child; True when all have ended."""
        deadline = time.monotonic() + timeout
        for proc in self.procs.values():
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(max(0.0, deadline - time.monotonic()))
        return all(proc.poll() is not None for proc in self.procs.values())

    def stop(self, grace: float) -> None:
        """SIGINT to the children still running, SIGKILL to those still there after ``grace``."""
        self.interrupt()
        if self.wait_all(grace):
            return
        for name, proc in self.procs.items():
            if proc.poll() is None:
                logger.warning("%s did not stop within %.1f s: killed", name, grace)
                self.stopped.add(name)
                proc.kill()
                proc.wait()


class _DeferredSignals:
    """SIGINT, SIGTERM and SIGHUP set a flag that :meth:`check` turns into
    :class:`~hil.ending.RunInterrupted` (main thread only; elsewhere, and after
    :meth:`restore`, the signals act as before): the monitor takes a signal between two
    frames, never inside one, so its counts and the recording stay equal frame for frame."""

    SIGNALS: ClassVar[dict[int, EndReason]] = {
        signal.SIGINT: EndReason.SIGINT, signal.SIGTERM: EndReason.SIGTERM,
        signal.SIGHUP: EndReason.SIGHUP}

    def __init__(self) -> None:
        self.requested: EndReason | None = None
        self._previous: dict[int, Any] = {}
        if threading.current_thread() is threading.main_thread():
            for signum in self.SIGNALS:
                self._previous[signum] = signal.signal(signum, self._handle)

    def _handle(self, signum: int, _frame: object) -> None:
        if self.requested is None:
            self.requested = self.SIGNALS.get(signum, EndReason.SIGTERM)

    def check(self) -> None:
        """Raise the deferred signal, if any."""
        if self.requested is not None:
            reason, self.requested = self.requested, None
            self.restore()
            raise RunInterrupted(reason)

    def restore(self) -> None:
        """Put the previous handlers back (once)."""
        for signum, previous in self._previous.items():
            if signal.getsignal(signum) == self._handle:
                signal.signal(signum, previous)
        self._previous = {}


def _tail(path: Path, lines: int = 8) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace").strip().splitlines()
    except OSError:
        return ""
    return "\n".join(text[-lines:])


class _ErrorListener(can.Listener):
    """Notes the first error of the monitor's receive thread (a lost hub), quietly."""

    def __init__(self) -> None:
        self.error: Exception | None = None

    def on_message_received(self, msg: can.Message) -> None:
        pass

    def on_error(self, exc: Exception) -> None:
        if self.error is None:
            self.error = exc
        time.sleep(0.05)  # the notifier retries at once: do not spin


@contextlib.contextmanager
def _monitor(settings: BusSettings, *, armed: bool,
             ) -> Iterator[tuple[can.BufferedReader, _ErrorListener]]:
    # the one interlock, before any node starts (the nodes check again themselves)
    bus = open_armed_bus(settings, armed=armed, what="the bench's nodes")
    reader = can.BufferedReader()
    errors = _ErrorListener()
    try:
        notifier = can.Notifier(bus, [reader, errors], timeout=0.05)
        try:
            yield reader, errors
        finally:
            notifier.stop()
    finally:
        shutdown_quietly(bus)


def _alive(pid: int | None) -> bool:
    if pid is None:
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # a zombie (killed, not yet reaped by its parent, this process) counts as gone
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as handle:
            return handle.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return True


WATCHDOG_WAIT_MAX_S = 0.8
"""Real time, firmware dead: the longest the plant's own watchdog is waited for (then the
plant is stopped, within ``stop_grace``: 0.1 s to notice + 0.8 + 1.0 < 2 s in all)."""
CUT_OFF_WAIT_S = 0.8
"""Real time, the hub gone: how long the plant is given to notice it (its next tick) and
step its safe state for ``safe_hold_s`` (unpaced, milliseconds) before it is stopped (the
same 2 s bound in all as :data:`WATCHDOG_WAIT_MAX_S`)."""

DISK_FULL_HINTS = ("No space left", "File too large", "Disk quota")
"""What a node's error line says when it stopped on a full disk (its exit code is 3)."""


def run_bench(
    config: BenchConfig,
    config_path: Path,
    out: Path,
    settings: BusSettings,
    *,
    child_args: list[str],
    log_file: Path | None = None,
    log_time: LogTime = LogTime.SIM,
    armed: bool = False,
    progress: Callable[[int, int], None] | None = None,
    verbose: bool = False,
    startup_timeout: float = 120.0,
    on_message: Callable[[can.Message], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    on_started: Callable[[], None] | None = None,
    stop_grace: float = 1.0,
    codec: Codec | None = None,
) -> BenchOutcome:
    """Run plant and firmware as two processes on the configured bus until either ends.

    However the run ends (completed, a node or the hub lost, a signal, a full disk),
    every process is stopped within ``stop_grace`` s of it, the recording is closed,
    and the outcome names the :class:`~hil.ending.EndReason`; the nodes' streamed
    tables in ``out/nodes`` hold the steps completed.

    ``on_message`` sees every frame the monitor drains (a dashboard's feed);
    ``should_stop`` is polled by the loop, True stops the run as Ctrl-C does;
    ``on_started`` is called once, when the first measurement is on the bus. ``codec`` is
    the caller's (the process's one; default: built here).
    ``log_file`` records every frame the monitor sees (python-can's writer for its suffix,
    timestamps per ``log_time``); it is finalised whatever ends the run. The children get
    ``settings`` (with ``auto`` resolved) unchanged, as one ``--bus-settings`` argument, and
    ``child_args`` (the effective config, serialised once by the caller; ``--arm``); the
    mode is ``config.timing.mode``.
    """
    work = out / "nodes"
    work.mkdir(parents=True, exist_ok=True)
    for stale in (*NODE_FILES, "plant_log.npz", "firmware_record.npz", "plant_timing.npz",
                  "firmware_link.npz", "plant_faults.json", "firmware_faults.json",
                  "rt_plant.json", "rt_firmware.json", "rt_bench.json"):
        (work / stale).unlink(missing_ok=True)
    steps = config.steps
    if codec is None:
        codec = Codec(node_id=settings.node_id, e2e_key=e2e_key_of(settings))
    monitor_rx = FrameReceiver(codec, max_delta=config.link.e2e_max_delta_counter,
                               min_ok=config.link.e2e_min_ok_to_valid)
    children = _Children()
    reason: EndReason | None = None
    messages: list[str] = []
    seen = 0
    realtime = config.timing.mode is BenchMode.REALTIME
    # real time: after the firmware dies, give the plant's watchdog time to latch the
    # safe state (the physics under test) before stopping it
    watchdog_wall = (config.timing.watchdog_ticks * config.control_period
                     * config.timing.time_scale)
    recording: Recording | None = None
    babble: BabbleNode | None = None
    with contextlib.ExitStack() as stack:
        resolved = stack.enter_context(transport(settings.interface, settings.channel))
        channel = str(resolved.channel)
        logger.info("bench bus: %s %s (%s)", resolved.interface, channel, resolved.reason)
        node_settings = replace(settings, interface=resolved.interface, channel=channel)
        reader, errors = stack.enter_context(_monitor(node_settings, armed=armed))
        if log_file is not None:
            # finalised by the stack whatever ends the run
            recording = stack.enter_context(Recording(
                log_file, time_mode=log_time, period=config.control_period,
                measurement_id=codec.frame_ids["Measurement"]))
        bus_args = settings_argument(node_settings)
        if any(e.kind is FaultKind.BABBLE for e in config.faults.entries):
            babble_bus = open_armed_bus(node_settings, armed=armed,
                                        what="babble frames (a fault flood)")
            stack.callback(shutdown_quietly, babble_bus)
            babble = BabbleNode(config, babble_bus, codec.sibling())
            stack.callback(babble.stop)
        signals = _DeferredSignals()
        stack.callback(signals.restore)
        start = time.perf_counter()
        try:
            for name in ("firmware", "plant"):
                cmd = _child_command(name, config_path, work, bus_args, child_args,
                                     verbose=verbose)
                children.start(name, cmd, work / f"{name}.log")
            plant = children.procs["plant"]
            firmware = children.procs["firmware"]
            own_cpus = bench_cpus(config.timing) if realtime else ()
            if own_cpus:  # the nodes pinned themselves from the mask they inherited
                pinned = {role: pin_process(pid, own_cpus) for role, pid in
                          (("monitor", os.getpid()), ("hub", resolved.hub_pid))
                          if pid is not None}
                write_report(work, "bench", RtReport(applied={
                    "cpus": list(own_cpus), "pinned": sorted(r for r, ok in pinned.items() if ok)}))
            meas_id = codec.frame_ids["Measurement"]
            while plant.poll() is None:
                signals.check()
                msg = reader.get_message(0.1)
                while msg is not None:
                    frame = monitor_rx.handle_message(msg)
                    if recording is not None:
                        recording.write(msg)
                    if on_message is not None:
                        on_message(msg)
                    flood = babble is not None and babble.observe(msg, frame)
                    if not flood and msg.arbitration_id == meas_id:
                        if seen == 0:
                            if on_started is not None:
                                on_started()
                            if babble is not None:
                                babble.start()
                        seen += 1
                    msg = None if signals.requested else reader.get_message(0.0)
                if progress is not None:
                    progress(min(seen, steps), steps)
                if should_stop is not None and should_stop():
                    reason = EndReason.QUIT
                    break
                if not _alive(resolved.hub_pid) or errors.error is not None:
                    reason = EndReason.TRANSPORT_ERROR
                    messages.append("the CAN hub is gone" if not _alive(resolved.hub_pid)
                                    else f"bus lost: {errors.error}")
                    if realtime:  # the plant notices within a tick, then steps its safe state
                        with contextlib.suppress(subprocess.TimeoutExpired):
                            plant.wait(CUT_OFF_WAIT_S)
                    break
                if firmware.poll() is not None and firmware.returncode != 0:
                    reason = _node_reason(children.tail("firmware"), work)
                    messages.append(f"firmware ended with exit code {firmware.returncode}:"
                                    f" {children.tail('firmware', 1)}")
                    if realtime and reason is EndReason.PEER_LOST:
                        with contextlib.suppress(subprocess.TimeoutExpired):
                            plant.wait(min(WATCHDOG_WAIT_MAX_S, watchdog_wall + 0.3))
                    break
                if seen == 0 and time.perf_counter() - start > startup_timeout:
                    reason = EndReason.TRANSPORT_ERROR
                    messages.append(f"no measurement on the bus within "
                                    f"{startup_timeout:.0f} s")
                    break
        except KeyboardInterrupt as exc:
            reason = interrupt_reason(exc)
        finally:
            signals.restore()
            ignore_signals()  # from here on the run is being wound up and written
            if babble is not None:
                babble.stop()
            if reason is None and "plant" in children.procs and \
                    children.procs["plant"].returncode in (0, 1):
                children.wait_all(stop_grace)  # the firmware follows the plant's STOP
            children.stop(stop_grace)
        wall = time.perf_counter() - start
        time.sleep(0.05)
        msg = reader.get_message(0.0)
        while msg is not None:
            monitor_rx.handle_message(msg)
            if recording is not None:
                recording.write(msg)
            msg = reader.get_message(0.0)
    plant_rc = children.procs["plant"].returncode if "plant" in children.procs else None
    fw_rc = children.procs["firmware"].returncode if "firmware" in children.procs else None
    # a child this orchestrator stopped ends with 130, by SIGINT itself (-2: it was
    # finishing and Python had restored the default handler) or SIGKILL after the grace
    by_us = (EXIT_SIGINT, -signal.SIGINT, -signal.SIGKILL)
    codes = {name: (None if name in children.stopped and rc in by_us else rc)
             for name, rc in (("plant", plant_rc), ("firmware", fw_rc))}
    for name, rc in codes.items():
        if rc not in (0, None) and not (name == "plant" and rc == 1):
            messages.append(f"{name} exited with {rc}:\n{children.tail(name)}")
    if reason is None:
        reason = _reason_from_nodes(work, children, codes["plant"], codes["firmware"])
    if reason in (EndReason.COMPLETED, EndReason.WATCHDOG) and codes["firmware"] == 0:
        # the periods after the firmware's last measurement (the last ones lost on the
        # link, or it stopped commanding after its safe-state request): a firmware that
        # ended normally held its belief, one row per control period, as offline
        plant_rows = int(read_status(work / PLANT_STATUS).get("steps", 0))
        hold_record_tail(work, plant_rows)
    return BenchOutcome(
        interface=resolved.interface, channel=channel, transport_reason=resolved.reason,
        work=work, monitor=monitor_rx.stats, loop_wall_s=wall, plant_exit=plant_rc,
        firmware_exit=fw_rc, ended_by=reason, messages=messages, seen_measurements=seen,
        recorded_frames=None if recording is None else recording.frames,
        babble=babble.as_dict() if babble is not None else None)


def _node_reason(tail: str, work: Path) -> EndReason:
    """Why a node that exited with an error did: its last words (or a full disk)."""
    if any(hint in tail for hint in DISK_FULL_HINTS) or _disk_nearly_full(work):
        return EndReason.DISK_FULL
    if "bus lost" in tail:
        return EndReason.TRANSPORT_ERROR
    return EndReason.PEER_LOST


def _disk_nearly_full(work: Path) -> bool:
    try:
        return shutil.disk_usage(work).free < 64 * 1024
    except OSError:
        return False


def _reason_from_nodes(work: Path, children: _Children, plant_rc: int | None,
                       fw_rc: int | None) -> EndReason:
    """How a run ended that the orchestrator did not end itself: from the nodes' exits."""
    for name, rc in (("plant", plant_rc), ("firmware", fw_rc)):
        if rc == EXIT_TRANSPORT:
            return _node_reason(children.tail(name), work)
    if plant_rc is not None and plant_rc not in (0, 1):
        return EndReason.PEER_LOST
    if fw_rc not in (0, None):
        return EndReason.PEER_LOST
    if plant_rc == 1:
        return EndReason.WATCHDOG
    return EndReason.COMPLETED


def node_fault_records(out: Path) -> dict[str, Any]:
    """What the nodes wrote about their link faults (``nodes/*_faults.json``)."""
    nodes: dict[str, Any] = {}
    for name in ("plant", "firmware"):
        path = out / "nodes" / f"{name}_faults.json"
        if path.exists():
            nodes[name] = json.loads(path.read_text(encoding="utf-8"))
    return nodes


def bus_summary(outcome: BenchOutcome) -> dict[str, Any]:
    """The ``bus`` object of metrics.json (docs/design/spec.md §5)."""
    return {
        "interface": outcome.interface,
        "channel": outcome.channel,
        "frames": dict(outcome.monitor.frames),
    }


