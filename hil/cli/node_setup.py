"""What `hil plant` and `hil firmware` share: options, checks and opening the node's bus."""

from __future__ import annotations

import logging
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING

from hil.cli.busargs import (
    add_bus_options,
    bus_settings,
    check_armed,
    extra_bus_kwargs,
    open_settings_bus,
    require_standalone_bus,
)
from hil.cli.common import (
    add_config_argument,
    add_rt_priority_argument,
    check_realtime_config,
    load_config,
)
from hil.config import BenchMode
from hil.ending import EndReason, ignore_signals, interrupt_reason
from hil.errors import DiskFullError, TransportError
from hil.link.bus import shutdown_quietly
from hil.link.codec import Codec
from hil.report.outputs import prepare_out_dir

if TYPE_CHECKING:
    import argparse
    from collections.abc import Callable
    from pathlib import Path

    import can

    from hil.config import BenchConfig, BusSettings


def add_node_arguments(parser: argparse.ArgumentParser, *, out_help: str,
                       mode_help: str) -> None:
    """CONFIG, --out, --time-scale, --mode and the bus options of a node command."""
    add_config_argument(parser)
    parser.add_argument("--out", required=True, metavar="DIR", help=out_help)
    parser.add_argument("--time-scale", type=float, default=None, metavar="X",
                        help="override [timing] time_scale")
    add_rt_priority_argument(parser)
    parser.add_argument("--mode", choices=[m.value for m in BenchMode], default=None,
                        help=mode_help)


@dataclass(frozen=True, slots=True)
class NodeSetup:
    """A node's validated config, mode, bus settings, output directory, codec and open bus."""

    config: BenchConfig
    mode: BenchMode
    settings: BusSettings
    out: Path
    codec: Codec
    bus: can.BusABC


def setup_node(args: argparse.Namespace, energises: str) -> NodeSetup:
    """Load and check everything a node needs, then open its bus (arming checked first)."""
    config = load_config(args)
    mode = BenchMode(args.mode) if args.mode else config.timing.mode
    check_realtime_config(config, mode)
    settings = require_standalone_bus(bus_settings(config.bus, args))
    check_armed(settings, args.arm, energises)
    out = prepare_out_dir(args.out)
    codec = Codec(node_id=settings.node_id)
    bus = open_settings_bus(settings, **extra_bus_kwargs(args))
    return NodeSetup(config=config, mode=mode, settings=settings, out=out, codec=codec, bus=bus)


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


__all__ = ["NodeSetup", "add_bus_options", "add_node_arguments", "run_node_lifecycle",
           "setup_node"]
