"""``hil bench`` orchestration: hub (when needed), firmware and plant processes, a passive
monitor that counts (and optionally records) every frame, and the merge of both logs
into the same metrics.json / trace.npz as the offline twin."""

from __future__ import annotations

import contextlib
import logging
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import can

from hil.errors import TransportError
from hil.link.bus import transport
from hil.link.codec import Codec
from hil.link.receiver import FrameReceiver
from hil.runtime.connect import open_settings_bus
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


def _tail(path: Path, lines: int = 8) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace").strip().splitlines()
    except OSError:
        return ""
    return "\n".join(text[-lines:])


@contextlib.contextmanager
def _monitor(interface: str, channel: str, settings: BusSettings,
             log_file: Path | None) -> Iterator[tuple[can.BufferedReader, can.BusABC]]:
    bus = open_settings_bus(replace(settings, interface=interface, channel=channel))
    reader = can.BufferedReader()
    listeners: list[can.Listener] = [reader]
    logger_listener = None
    if log_file is not None:
        logger_listener = can.Logger(str(log_file))
        listeners.append(logger_listener)
    notifier = can.Notifier(bus, listeners, timeout=0.05)
    try:
        yield reader, bus
    finally:
        notifier.stop()
        if logger_listener is not None:
            logger_listener.stop()
        bus.shutdown()


def run_bench(
    config: BenchConfig,
    config_path: Path,
    out: Path,
    settings: BusSettings,
    *,
    overrides: list[str],
    log_file: Path | None = None,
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
    """
    work = out / "nodes"
    work.mkdir(parents=True, exist_ok=True)
    for stale in ("plant_log.npz", "firmware_record.npz", "plant_timing.npz",
                  "firmware_link.npz", "rt_plant.json", "rt_firmware.json"):
        (work / stale).unlink(missing_ok=True)
    steps = config.steps
    codec = Codec(node_id=settings.node_id)
    monitor_rx = FrameReceiver(codec)
    children = _Children()
    interrupted = False
    with transport(settings.interface, settings.channel) as resolved:
        channel = str(resolved.channel)
        logger.info("bench bus: %s %s (%s)", resolved.interface, channel, resolved.reason)
        with _monitor(resolved.interface, channel, settings, log_file) as (reader, _bus):
            bus_args = ["-i", resolved.interface, "-c", channel,
                        "--node-id", str(settings.node_id)]
            for name in ("firmware", "plant"):
                cmd = _child_command(name, config_path, work, bus_args, overrides,
                                     verbose=verbose)
                children.start(name, cmd, work / f"{name}.log")
            start = time.perf_counter()
            plant = children.procs["plant"]
            firmware = children.procs["firmware"]
            meas_id = codec.frame_ids["Measurement"]
            seen = 0
            try:
                while plant.poll() is None:
                    msg = reader.get_message(0.1)
                    while msg is not None:
                        monitor_rx.handle_message(msg)
                        if on_message is not None:
                            on_message(msg)
                        if msg.arbitration_id == meas_id:
                            if seen == 0 and on_started is not None:
                                on_started()
                            seen += 1
                        msg = reader.get_message(0.0)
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
                children.stop(timeout=15.0)
            wall = time.perf_counter() - start
            time.sleep(0.05)
            msg = reader.get_message(0.0)
            while msg is not None:
                monitor_rx.handle_message(msg)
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
    plant_timing = (load_plant_timing(work / "plant_timing.npz")
                    if (work / "plant_timing.npz").exists() else PlantTiming())
    fw_link = (load_link_counters(work / "firmware_link.npz")[0]
               if (work / "firmware_link.npz").exists() else LinkCounters())
    if messages and not interrupted:
        raise TransportError("bench run failed:\n" + "\n".join(messages))
    return BenchOutcome(
        interface=resolved.interface, channel=channel, transport_reason=resolved.reason,
        plant=plant_log, samples=samples, firmware=record, monitor=monitor_rx.stats,
        loop_wall_s=wall, plant_exit=plant_rc, firmware_exit=fw_rc, plant_timing=plant_timing,
        firmware_link=fw_link, interrupted=interrupted, messages=messages)


def bus_summary(outcome: BenchOutcome) -> dict[str, Any]:
    """The ``bus`` object of metrics.json (SPEC §5)."""
    return {
        "interface": outcome.interface,
        "channel": outcome.channel,
        "frames": dict(outcome.monitor.frames),
    }


