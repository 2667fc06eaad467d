"""What `hil plant` and `hil firmware` share: options, checks, opening the node's bus, its
recording and the one-line summary it prints when it ends."""

from __future__ import annotations

import json
import logging
import sys
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING

from hil.cli.busargs import (
    add_bus_options,
    bus_settings,
    open_armed_bus,
    refuse_in_process_bus,
    require_standalone_bus,
)
from hil.cli.common import (
    add_config_argument,
    add_effective_config_argument,
    add_log_options,
    add_rt_priority_argument,
    check_realtime_config,
    load_config,
    log_time_of,
    with_mode,
)
from hil.config import BenchMode, e2e_key_of
from hil.ending import EndReason, ignore_signals, interrupt_reason
from hil.errors import DiskFullError, TransportError
from hil.faults.schedule import FaultKind
from hil.faults.schedule import Mode as FaultMode
from hil.link.bus import shutdown_quietly
from hil.link.catalogue import check_sensors_fit
from hil.link.codec import Codec
from hil.link.recording import Recording
from hil.store.files import jsonable, prepare_out_dir, write_json

if TYPE_CHECKING:
    import argparse
    from collections.abc import Callable
    from pathlib import Path

    import can

    from hil.config import BenchConfig, BusSettings
    from hil.runtime.node import NodeLink

logger = logging.getLogger(__name__)


def add_node_arguments(parser: argparse.ArgumentParser, *, out_help: str,
                       mode_help: str) -> None:
    """CONFIG, --out, --time-scale, --mode, --log/--log-time (the bus options come from
    :func:`add_bus_options`)."""
    add_config_argument(parser)
    parser.add_argument("--out", required=True, metavar="DIR", help=out_help)
    parser.add_argument("--time-scale", type=float, default=None, metavar="X",
                        help="override [timing] time_scale")
    add_rt_priority_argument(parser)
    parser.add_argument("--mode", choices=[m.value for m in BenchMode], default=None,
                        help=mode_help)
    add_log_options(parser)
    add_effective_config_argument(parser)


@dataclass(frozen=True, slots=True)
class NodeSetup:
    """A node's validated config (its ``bus`` = the merged settings), mode, bus settings,
    output directory, codec, open bus and recording (None without ``--log``)."""

    config: BenchConfig
    mode: BenchMode
    settings: BusSettings
    out: Path
    codec: Codec
    bus: can.BusABC
    recording: Recording | None

    def attach(self, link: NodeLink) -> None:
        """Let the recording see every frame the node sends and receives."""
        if self.recording is not None:
            link.tap = self.recording.write

    def close(self) -> None:
        """Finalise the recording and shut the bus down (each once)."""
        try:
            if self.recording is not None:
                self.recording.close()
        finally:
            shutdown_quietly(self.bus)


def bus_state(bus: can.BusABC, settings: BusSettings) -> dict[str, object]:
    """What the opened bus says about itself, next to the settings it was opened with."""
    protocol = getattr(bus, "protocol", None)
    return {
        "class": type(bus).__name__,
        "channel_info": str(bus.channel_info),
        "protocol": getattr(protocol, "name", str(protocol)),
        "settings": asdict(settings),
    }


def setup_node(args: argparse.Namespace, energises: str, *, role: str) -> NodeSetup:
    """Load and check everything a node needs, open its bus, check arming (by what the bus
    says it is) before anything is sent, and open its recording."""
    config = load_config(args)
    mode = BenchMode(args.mode) if args.mode else config.timing.mode
    config = with_mode(config, mode)
    check_realtime_config(config, mode)
    config.faults.check_mode(FaultMode(mode.value))
    if any(e.kind is FaultKind.BABBLE for e in config.faults.entries):
        logger.warning("babble faults are sent by `hil bench`'s flood node; this node alone "
                       "does not send them")
    settings = bus_settings(config.bus, args, where=f"{args.config}: [bus]")
    refuse_in_process_bus(settings, f"hil {role} (its peer is another process)")
    settings = require_standalone_bus(settings)
    # started by `hil bench`: the run's key came in the settings; alone: per_run is 0
    settings = replace(settings, e2e_key=e2e_key_of(settings))
    log_time = log_time_of(args, mode)
    codec = Codec(node_id=settings.node_id, e2e_key=e2e_key_of(settings))
    check_sensors_fit(config, codec)
    out = prepare_out_dir(args.out)
    # the config this node runs with, as it received it (hil bench: the effective config)
    write_json(out / f"{role}_config.json", {"mode": mode.value, "config": jsonable(config)})
    bus = open_armed_bus(settings, armed=args.arm, what=energises)
    try:
        (out / f"{role}_bus.json").write_text(json.dumps(bus_state(bus, settings), indent=2),
                                              encoding="utf-8")
        recording = None if args.log is None else Recording(
            args.log, time_mode=log_time, period=config.control_period,
            measurement_id=codec.frame_ids["Measurement"])
    except BaseException:
        shutdown_quietly(bus)
        raise
    return NodeSetup(config=replace(config, bus=settings), mode=mode, settings=settings,
                     out=out, codec=codec, bus=bus, recording=recording)


logger = logging.getLogger(__name__)


def run_node_lifecycle(
    name: str,
    body: Callable[[], None],
    flush: Callable[[EndReason | None, str | None], None],
    close: Callable[[], None],
    bus: can.BusABC,
    *,
    debug: bool = False,
) -> tuple[EndReason, str | None]:
    """Run a node's ``body`` and end it cleanly however it ends.

    Signals (SIGINT, SIGTERM, SIGHUP), a lost bus or peer, a full disk: the node's
    buffered records are flushed with the reason, its files closed, its bus shut
    down; returns ``(reason, error message or None)``. No traceback unless ``debug``.
    """
    reason, error = EndReason.COMPLETED, None
    try:
        body()
    except KeyboardInterrupt as exc:
        ignore_signals()
        reason = interrupt_reason(exc)
    except DiskFullError as exc:
        ignore_signals()
        reason, error = EndReason.DISK_FULL, str(exc)
    except TransportError as exc:
        ignore_signals()
        text = str(exc)
        reason = EndReason.TRANSPORT_ERROR if "bus lost" in text else EndReason.PEER_LOST
        error = text
        if debug:
            logger.exception("%s failed", name)
    try:
        flush(reason, error)
    except DiskFullError as exc:
        reason, error = EndReason.DISK_FULL, str(exc)
    finally:
        close()
        shutdown_quietly(bus)
    if error is not None:
        print(f"error: {name}: {error}", file=sys.stderr)
    return reason, error



def print_summary(role: str, *, steps: int, link: NodeLink, ended: str,
                  recording: Recording | None) -> None:
    """The one line a node prints when it ends (stderr: stdout stays for results)."""
    stats = link.receiver.stats
    bad = stats.corrupt + stats.lost + stats.duplicate + stats.out_of_order
    rec = "" if recording is None else f", {recording.frames} frames recorded to {recording.path}"
    errors = f", {stats.error_frames} error frames" if stats.error_frames else ""
    if stats.second_sender:
        names = ", ".join(f"{n} x{c}" for n, c in sorted(stats.second_sender.items()))
        errors += f"; a second sender on its ids: {names}"
        logger.warning("%s: another sender used its identifiers: %s", role, names)
    print(f"{role}: {steps} steps, {link.sent} frames sent, {link.received} received "
          f"({bad} bad{errors}), faults {link.faults.name or 'NONE'}, ended: {ended}{rec}",
          file=sys.stderr)


__all__ = ["NodeSetup", "add_bus_options", "add_node_arguments", "print_summary",
           "run_node_lifecycle", "setup_node"]
