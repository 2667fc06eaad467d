"""``hil bench`` orchestration: hub (when needed), firmware and plant processes, a passive
monitor that counts (and optionally records) every frame, and the merge of both logs
into the same metrics.json / trace.npz as the offline twin."""

from __future__ import annotations

import contextlib
import json
import logging
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import can

from hil.errors import TransportError
from hil.faults.schedule import FaultKind
from hil.link.bus import transport
from hil.link.codec import Codec
from hil.link.receiver import FrameReceiver
from hil.link.recording import LogTime, Recording
from hil.runtime.babble import BabbleNode
from hil.runtime.connect import open_armed_bus, settings_argument
from hil.runtime.records import (
    LinkCounters,
    PlantTiming,
    load_firmware_record,
    load_link_counters,
    load_plant_log,
    load_plant_timing,
)

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator
    from pathlib import Path

    from hil.config import BenchConfig, BusSettings
    from hil.link.receiver import LinkStats
    from hil.plant.emulator import PlantLog
    from hil.plant.pmsm import SampleLog
    from hil.runtime.records import FirmwareRecord

logger = logging.getLogger(__name__)

EXIT_INTERRUPTED = 130


@dataclass(slots=True)
class BenchOutcome:
    """What a bench run left: both logs, the monitor's view of the bus, exit codes."""

    interface: str
    channel: str
    transport_reason: str
    plant: PlantLog
    samples: SampleLog
    firmware: FirmwareRecord
    monitor: LinkStats
    loop_wall_s: float
    plant_exit: int
    firmware_exit: int
    plant_timing: PlantTiming = field(default_factory=PlantTiming)
    firmware_link: LinkCounters = field(default_factory=LinkCounters)
    interrupted: bool = False
    messages: list[str] = field(default_factory=list)
    recorded_frames: int | None = None
    """Frames written to ``--log`` (None without one)."""
    babble: dict[str, Any] | None = None
    """What the flood node sent (real-time ``babble`` faults), as ``*_faults.json``."""


def _child_command(sub: str, config_path: Path, out: Path, bus_args: list[str],
                   overrides: list[str], *, verbose: bool) -> list[str]:
    cmd = [sys.executable, "-m", "hil.cli.main"]
    if verbose:
        cmd.append("-v")
    return [*cmd, sub, str(config_path), "--out", str(out), *bus_args, *overrides]


class _Children:
    """Both node processes; terminated together on error or interrupt."""

    def __init__(self) -> None:
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def start(self, name: str, cmd: list[str], log: Path) -> None:
        logger.debug("starting %s: %s", name, " ".join(cmd))
        handle = log.open("wb")
        self.procs[name] = subprocess.Popen(
            cmd, stdout=handle, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        handle.close()

    def interrupt(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    proc.send_signal(signal.SIGINT)

    def wait_all(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        for proc in self.procs.values():
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(max(0.0, deadline - time.monotonic()))

    def stop(self, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        for proc in self.procs.values():
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(max(0.1, deadline - time.monotonic()))
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()


class _DeferredInterrupt:
    """SIGINT sets a flag that :meth:`check` turns into KeyboardInterrupt (main thread only;
    elsewhere, and after :meth:`restore`, SIGINT acts as before)."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: Any = None
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)

    def _handle(self, _signum: int, _frame: object) -> None:
        self.requested = True

    def check(self) -> None:
        """Raise the deferred Ctrl-C, if any."""
        if self.requested:
            self.requested = False
            self.restore()
            raise KeyboardInterrupt

    def restore(self) -> None:
        """Put the previous SIGINT handler back (once)."""
        if self._previous is not None:
            if signal.getsignal(signal.SIGINT) == self._handle:
                signal.signal(signal.SIGINT, self._previous)
            self._previous = None


def _tail(path: Path, lines: int = 8) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace").strip().splitlines()
    except OSError:
        return ""
    return "\n".join(text[-lines:])


@contextlib.contextmanager
def _monitor(settings: BusSettings, *, armed: bool,
             ) -> Iterator[tuple[can.BufferedReader, can.BusABC]]:
    # the one interlock, before any node starts (the nodes check again themselves)
    bus = open_armed_bus(settings, armed=armed, what="the bench's nodes")
    reader = can.BufferedReader()
    notifier = can.Notifier(bus, [reader], timeout=0.05)
    try:
        yield reader, bus
    finally:
        notifier.stop()
        bus.shutdown()


def run_bench(
    config: BenchConfig,
    config_path: Path,
    out: Path,
    settings: BusSettings,
    *,
    overrides: list[str],
    log_file: Path | None = None,
    log_time: LogTime = LogTime.SIM,
    armed: bool = False,
    progress: Callable[[int, int], None] | None = None,
    verbose: bool = False,
    startup_timeout: float = 120.0,
    on_message: Callable[[can.Message], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    on_started: Callable[[], None] | None = None,
) -> BenchOutcome:
    """Run plant and firmware as two processes on the configured bus and collect both logs.

    ``on_message`` sees every frame the monitor drains (a dashboard's feed);
    ``should_stop`` is polled by the loop, True stops the run as Ctrl-C does;
    ``on_started`` is called once, when the first measurement is on the bus.
    ``log_file`` records every frame the monitor sees (python-can's writer for its suffix,
    timestamps per ``log_time``); it is finalised whatever ends the run. The children get
    ``settings`` (with ``auto`` resolved) unchanged, as one ``--bus-settings`` argument.
    """
    work = out / "nodes"
    work.mkdir(parents=True, exist_ok=True)
    for stale in ("plant_log.npz", "firmware_record.npz", "plant_timing.npz",
                  "firmware_link.npz", "plant_faults.json", "firmware_faults.json",
                  "rt_plant.json", "rt_firmware.json"):
        (work / stale).unlink(missing_ok=True)
    steps = config.steps
    codec = Codec(node_id=settings.node_id)
    monitor_rx = FrameReceiver(codec, max_delta=config.link.e2e_max_delta_counter,
                               min_ok=config.link.e2e_min_ok_to_valid)
    children = _Children()
    interrupted = False
    recording: Recording | None = None
    with contextlib.ExitStack() as stack:
        resolved = stack.enter_context(transport(settings.interface, settings.channel))
        channel = str(resolved.channel)
        logger.info("bench bus: %s %s (%s)", resolved.interface, channel, resolved.reason)
        node_settings = replace(settings, interface=resolved.interface, channel=channel)
        reader, _bus = stack.enter_context(_monitor(node_settings, armed=armed))
        if log_file is not None:
            recording = stack.enter_context(Recording(
                log_file, time_mode=log_time, period=config.control_period,
                measurement_id=codec.frame_ids["Measurement"]))
        bus_args = settings_argument(node_settings)
        for name in ("firmware", "plant"):
            cmd = _child_command(name, config_path, work, bus_args, overrides,
                                 verbose=verbose)
            children.start(name, cmd, work / f"{name}.log")
        start = time.perf_counter()
        plant = children.procs["plant"]
        firmware = children.procs["firmware"]
        meas_id = codec.frame_ids["Measurement"]
        seen = 0
        babble: BabbleNode | None = None
        if any(e.kind is FaultKind.BABBLE for e in config.faults.entries):
            babble_bus = open_armed_bus(node_settings, armed=armed,
                                        what="babble frames (a fault flood)")
            stack.callback(babble_bus.shutdown)
            babble = BabbleNode(config, babble_bus, Codec(node_id=settings.node_id))
            stack.callback(babble.stop)
        # Ctrl-C is taken between two frames, never inside one: the monitor's counts and
        # the recording stay equal frame for frame (the loop raises it at its next turn)
        sigint = _DeferredInterrupt()
        stack.callback(sigint.restore)
        try:
            while plant.poll() is None:
                sigint.check()
                msg = reader.get_message(0.1)
                while msg is not None:
                    monitor_rx.handle_message(msg)
                    if recording is not None:
                        recording.write(msg)
                    if on_message is not None:
                        on_message(msg)
                    if msg.arbitration_id == meas_id:
                        if seen == 0:
                            if on_started is not None:
                                on_started()
                            if babble is not None:
                                babble.start()
                        seen += 1
                    msg = None if sigint.requested else reader.get_message(0.0)
                if progress is not None:
                    progress(min(seen, steps), steps)
                if should_stop is not None and should_stop():
                    interrupted = True
                    children.interrupt()
                    break
                if firmware.poll() is not None and firmware.returncode != 0:
                    children.interrupt()
                    break
                if seen == 0 and time.perf_counter() - start > startup_timeout:
                    children.interrupt()
                    raise TransportError(
                        f"no measurement on the bus within {startup_timeout:.0f} s")
        except KeyboardInterrupt:
            interrupted = True
            # a terminal's Ctrl-C has reached the nodes too: give them a moment to
            # write their logs before forwarding one (for a SIGINT sent to us alone)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            children.wait_all(2.0)
            children.interrupt()
        finally:
            if babble is not None:
                babble.stop()
            children.stop(timeout=15.0)
        wall = time.perf_counter() - start
        time.sleep(0.05)
        msg = reader.get_message(0.0)
        while msg is not None:
            monitor_rx.handle_message(msg)
            if recording is not None:
                recording.write(msg)
            msg = reader.get_message(0.0)
    plant_rc = children.procs["plant"].returncode
    fw_rc = children.procs["firmware"].returncode
    messages = []
    # the plant exits 1 when its watchdog trips: a failed check, reported by timing.json
    plant_ok = (0, 1)
    for name, rc in (("plant", plant_rc), ("firmware", fw_rc)):
        ok = plant_ok if name == "plant" else (0,)
        if rc not in ok and not (interrupted and rc == EXIT_INTERRUPTED):
            messages.append(f"{name} exited with {rc}:\n{_tail(work / f'{name}.log')}")
    plant_path, fw_path = work / "plant_log.npz", work / "firmware_record.npz"
    if interrupted and seen == 0:
        raise KeyboardInterrupt  # before the run started: nothing to write
    if not plant_path.exists() or not fw_path.exists():
        detail = "\n".join(messages) or "a node wrote no log"
        raise TransportError(f"bench run failed:\n{detail}")
    plant_log, samples = load_plant_log(plant_path)
    record = load_firmware_record(fw_path)
    if not interrupted and 0 < len(record) < len(plant_log.t):
        # periods after the firmware's last measurement (the last ones lost on the link,
        # or it stopped commanding): its belief held, one row per control period
        record.hold(len(plant_log.t) - len(record))
    plant_timing = (load_plant_timing(work / "plant_timing.npz")
                    if (work / "plant_timing.npz").exists() else PlantTiming())
    fw_link = (load_link_counters(work / "firmware_link.npz")[0]
               if (work / "firmware_link.npz").exists() else LinkCounters())
    if messages and not interrupted:
        raise TransportError("bench run failed:\n" + "\n".join(messages))
    return BenchOutcome(
        interface=resolved.interface, channel=channel, transport_reason=resolved.reason,
        plant=plant_log, samples=samples, firmware=record, monitor=monitor_rx.stats,
        # SPEC §5: the loop alone, as the plant timed it (first to last control step);
        # the orchestrator's own span (children's start-up, logs) only if it is missing
        loop_wall_s=plant_timing.loop_wall_s if plant_timing.loop_wall_s > 0.0 else wall,
        plant_exit=plant_rc, firmware_exit=fw_rc, plant_timing=plant_timing,
        firmware_link=fw_link, interrupted=interrupted, messages=messages,
        recorded_frames=None if recording is None else recording.frames,
        babble=babble.as_dict() if babble is not None else None)


def node_fault_records(out: Path) -> dict[str, Any]:
    """What the nodes wrote about their link faults (``nodes/*_faults.json``)."""
    nodes: dict[str, Any] = {}
    for name in ("plant", "firmware"):
        path = out / "nodes" / f"{name}_faults.json"
        if path.exists():
            nodes[name] = json.loads(path.read_text(encoding="utf-8"))
    return nodes


def bus_summary(outcome: BenchOutcome) -> dict[str, Any]:
    """The ``bus`` object of metrics.json (SPEC §5)."""
    return {
        "interface": outcome.interface,
        "channel": outcome.channel,
        "frames": dict(outcome.monitor.frames),
    }


