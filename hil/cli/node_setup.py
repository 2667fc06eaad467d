"""What `hil plant` and `hil firmware` share: options, checks and opening the node's bus."""

from __future__ import annotations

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
from hil.link.codec import Codec
from hil.report.outputs import prepare_out_dir

if TYPE_CHECKING:
    import argparse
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


__all__ = ["NodeSetup", "add_bus_options", "add_node_arguments", "setup_node"]
