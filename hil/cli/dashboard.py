"""``hil dashboard``: a passive node that shows the bench's live states in the terminal."""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import threading
import time
from pathlib import Path

import can

from hil.cli.busargs import (
    add_bus_options,
    bus_settings,
    open_settings_bus,
    refuse_in_process_bus,
    require_standalone_bus,
)
from hil.cli.common import add_log_options, log_time_of
from hil.config import BenchConfig, BenchMode, BusSettings, e2e_key_of
from hil.dashboard.app import LiveDashboard
from hil.errors import ConfigError, TransportError
from hil.link.bus import is_virtual
from hil.link.codec import Codec
from hil.link.recording import LogTime, Recording

logger = logging.getLogger(__name__)

EPILOG = """\
examples:
  hil hub --port 47000 &        # where the kernel has no SocketCAN
  hil dashboard bench_configs/paper_mpc_position_designed.toml -i remote -c ws://127.0.0.1:47000/
  hil dashboard -i socketcan -c vcan0 --duration 10 --save-svg frame.svg > frame.txt
  hil dashboard bench_configs/paper_foc.toml -i pcan -c PCAN_USBBUS1 -b 1000000 --node-id 2

a passive listener: it never sends a frame, so it needs no --arm on a physical bus. It
decodes with the project's DBC for one node id (--node-id, else the config's [bus], else 1)
and counts lost / duplicate / corrupt frames like a node would. CONFIG is optional; it adds
the bus settings, the name, T_s (switching frequency in simulated time) and, in real time,
the nominal period. Bus load needs a bit rate and is "n/a" on virtual buses. Keys: q quit,
p pause/resume the display, r reset statistics. Without a terminal it prints the last frame
when it stops (--duration).
"""


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil dashboard``."""
    parser = subparsers.add_parser(
        "dashboard", help="live terminal dashboard of a running bench (passive)",
        description="Listen on a bus (vcan, the embedded hub, a physical adapter), decode "
        "every frame with the project's DBC and show currents, speed and position against "
        "their references, load torque true vs estimated, switching, firmware compute "
        "time, bus timing, losses, per-ID frame rates and node heartbeats.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("config", metavar="CONFIG", nargs="?", default=None,
                        help="bench config TOML (optional)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="exit after S seconds (default: until q or Ctrl-C)")
    parser.add_argument("--refresh", type=float, default=10.0, metavar="HZ",
                        help="display refresh rate (default: %(default)s)")
    parser.add_argument("--stale-after", type=float, default=1.0, metavar="S",
                        help="show values older than S seconds as stale (default: "
                        "%(default)s)")
    parser.add_argument("--no-keys", action="store_true",
                        help="do not read keys from the terminal")
    parser.add_argument("--nice", type=int, default=10, metavar="N",
                        help="lower this process's CPU priority by N (default: %(default)s): "
                        "a passive display yields the CPU to the bench's nodes")
    parser.add_argument("--save-svg", type=Path, default=None, metavar="FILE",
                        help="on exit, save the last frame as SVG")
    parser.add_argument("--save-text", type=Path, default=None, metavar="FILE",
                        help="on exit, save the last frame as plain text")
    parser.add_argument("--save-width", type=int, default=100, metavar="COLS",
                        help="columns of the saved frame (default: %(default)s)")
    add_log_options(parser)
    add_bus_options(parser, arm=False)
    parser.set_defaults(func=run)


class _Feeder(can.Listener):
    """Notifier listener: hands each message to the dashboard, remembers a bus failure."""

    def __init__(self, dashboard: LiveDashboard, recording: Recording | None = None) -> None:
        self.feed = dashboard.feed
        self.recording = recording
        self.error: Exception | None = None
        self.failed = threading.Event()

    def on_message_received(self, msg: can.Message) -> None:
        if self.recording is not None:
            self.recording.write(msg)
        self.feed(msg)

    def on_error(self, exc: Exception) -> None:
        self.error = exc
        self.failed.set()


def run(args: argparse.Namespace) -> int:
    """Execute ``hil dashboard``: 0 after q or --duration, 3 when the bus fails."""
    if args.duration is not None and args.duration <= 0:
        raise ConfigError("--duration must be > 0")
    if args.refresh <= 0 or args.stale_after <= 0:
        raise ConfigError("--refresh and --stale-after must be > 0")
    if args.nice > 0 and hasattr(os, "nice"):
        with contextlib.suppress(OSError):
            os.nice(args.nice)
    config = BenchConfig.from_toml(args.config) if args.config else None
    base = config.bus if config is not None else BusSettings()
    settings = bus_settings(base, args, where=f"{args.config or 'default'}: [bus]")
    refuse_in_process_bus(settings, "hil dashboard (it listens to other processes)")
    settings = require_standalone_bus(settings)
    virtual = is_virtual(settings.interface, settings.channel)
    title = config.name if config is not None else f"{settings.interface} {settings.channel}"
    control_period = config.control_period if config is not None else None
    nominal = None
    if config is not None and config.timing.mode is BenchMode.REALTIME:
        nominal = config.control_period * config.timing.time_scale
    codec = Codec(node_id=settings.node_id, e2e_key=e2e_key_of(settings))
    mode = config.timing.mode if config is not None else BenchMode.REALTIME
    log_time = log_time_of(args, mode)
    if args.log is not None and log_time is LogTime.SIM and config is None:
        raise ConfigError("--log-time sim needs CONFIG (its control period is the time step)")
    bus = open_settings_bus(settings)
    recording = None if args.log is None else Recording(
        args.log, time_mode=log_time,
        period=config.control_period if config is not None else 0.0,
        measurement_id=codec.frame_ids["Measurement"])
    code = 0
    try:
        with LiveDashboard(codec, title=title, refresh_hz=args.refresh,
                           bitrate=None if virtual else settings.bitrate, fd=settings.fd,
                           data_bitrate=None if virtual else settings.data_bitrate,
                           control_period=control_period, nominal_period=nominal,
                           stale_after=args.stale_after,
                           keys=False if args.no_keys else None) as dash:
            feeder = _Feeder(dash, recording)
            notifier = can.Notifier(bus, [feeder], timeout=0.05)
            try:
                end = None if args.duration is None else time.monotonic() + args.duration
                while not dash.quit_requested and not feeder.failed.is_set():
                    if end is not None and time.monotonic() >= end:
                        break
                    time.sleep(0.05)
            finally:
                notifier.stop()
            if args.save_svg is not None or args.save_text is not None:
                dash.save(svg=args.save_svg, text=args.save_text, width=args.save_width,
                          title=f"hil dashboard · {title}")
        if feeder.error is not None:
            raise TransportError(f"bus {settings.interface} {settings.channel} failed: "
                                 f"{feeder.error}")
    finally:
        if recording is not None:
            recording.close()
        bus.shutdown()
    return code
