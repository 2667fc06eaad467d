"""Bus options shared by the commands that touch a bus (python-can's own names)."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any

import can
import can.cli

from hil.errors import ConfigError
from hil.link.bus import is_virtual, resolve_auto
from hil.runtime.connect import open_settings_bus

__all__ = [
    "add_bus_options",
    "bus_settings",
    "check_armed",
    "extra_bus_kwargs",
    "open_settings_bus",
    "require_standalone_bus",
]

if TYPE_CHECKING:
    import argparse

    from hil.config import BusSettings

ARM_HELP = ("allow gate vectors / measurements on a non-virtual interface (a physical adapter "
            "can energise a real drive)")


def add_bus_options(parser: argparse.ArgumentParser, *, arm: bool = True) -> None:
    """python-can's bus arguments (-i/-c/-b/--fd/--data-bitrate/...) plus ours."""
    can.cli.add_bus_arguments(parser, group_title="bus (overrides the config's [bus])")
    group = parser.add_argument_group("node")
    group.add_argument("--node-id", type=int, default=None, help="axis node id 0..63")
    group.add_argument("--use-python-can-config", action="store_true",
                       help="let python-can read ~/.canrc and CAN_* variables (default: ignore)")
    if arm:
        group.add_argument("--arm", action="store_true", help=ARM_HELP)


def bus_settings(base: BusSettings, args: argparse.Namespace) -> BusSettings:
    """The config's [bus] with the command-line overrides applied."""
    changes: dict[str, Any] = {}
    if getattr(args, "interface", None):
        changes["interface"] = args.interface
    if getattr(args, "channel", None):
        changes["channel"] = args.channel
    if getattr(args, "bitrate", None):
        changes["bitrate"] = int(args.bitrate)
    if getattr(args, "fd", False):
        changes["fd"] = True
    if getattr(args, "data_bitrate", None):
        changes["data_bitrate"] = int(args.data_bitrate)
    if getattr(args, "node_id", None) is not None:
        if not 0 <= args.node_id <= 63:
            raise ConfigError(f"--node-id must be 0..63, got {args.node_id}")
        changes["node_id"] = args.node_id
    if getattr(args, "use_python_can_config", False):
        changes["use_python_can_config"] = True
    return replace(base, **changes)


def extra_bus_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """``--bus-kwargs`` and ``--timing`` as python-can would pass them."""
    kwargs: dict[str, Any] = {}
    for item in getattr(args, "bus_kwargs", None) or []:
        kwargs.update(item if isinstance(item, dict) else {})
    if getattr(args, "timing", None) is not None:
        kwargs["timing"] = args.timing
    return kwargs


def require_standalone_bus(settings: BusSettings) -> BusSettings:
    """Resolve ``auto`` for a node started alone (it cannot start a hub its peer would find)."""
    resolved = resolve_auto(settings.interface, settings.channel)
    if resolved.needs_hub:
        raise ConfigError(
            "interface 'auto' found no SocketCAN vcan0 here; a node started alone needs a "
            "shared bus: run `hil hub` and pass the printed `-i remote -c ws://127.0.0.1:PORT/`")
    return replace(settings, interface=resolved.interface, channel=resolved.channel)


def check_armed(settings: BusSettings, armed: bool, what: str) -> None:
    """Refuse (exit 2) to energise anything on a non-virtual bus without ``--arm``."""
    if not is_virtual(settings.interface, settings.channel) and not armed:
        raise ConfigError(
            f"{settings.interface} {settings.channel or ''} is not a virtual bus: {what} would "
            "reach real hardware. Re-run with --arm once the drive is safe to energise.")
