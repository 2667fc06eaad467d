"""Bus options of every command that touches a bus: python-can's own arguments
(``can.cli.add_bus_arguments``), merged with the config's ``[bus]`` in one place
(:func:`bus_settings`), handed to child processes unchanged (:func:`settings_argument`).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import can
import can.cli
import can.util

from hil.config.schema import PER_RUN
from hil.errors import ConfigError
from hil.link.bus import (
    AUTO,
    check_bus_kwargs,
    check_interface_name,
    interface_names,
    make_timing,
    require_armed,
    resolve_auto,
)
from hil.link.e2e import E2E_KEY_MAX, check_e2e_key
from hil.runtime.connect import (
    SETTINGS_OPTION,
    open_armed_bus,
    open_settings_bus,
    settings_argument,
    settings_from_json,
    settings_to_json,
)

__all__ = [
    "add_bus_options",
    "bus_settings",
    "check_armed",
    "open_armed_bus",
    "open_settings_bus",
    "refuse_in_process_bus",
    "require_standalone_bus",
    "settings_argument",
    "settings_from_json",
    "settings_to_json",
]

if TYPE_CHECKING:
    from collections.abc import Mapping

    from hil.config import BusSettings

ARM_HELP = ("allow frames that energise (measurements, gate vectors) on a bus that is not "
            "virtual by its own account: a python-can-remote server other than the embedded "
            "hub, a SocketCAN link the kernel does not call vcan, any adapter")

_UNSET: Any = argparse.SUPPRESS  # --e2e-key absent: keep [bus] e2e_key

_CLI_KEYS = ("interface", "channel", "bitrate", "fd", "data_bitrate")


def _interface_type(value: str) -> str:
    try:
        return check_interface_name(value, "-i/--interface")
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc).split(": ", 1)[1]) from exc


E2E_KEY_HELP = (
    "16-bit E2E key folded into every frame's DataID (0..65535, or per_run). `hil bench` "
    "draws one per run (per_run, the default) and hands it to both nodes; it is in the "
    "run's manifest.json. A node or tool started alone (hil plant, hil firmware, shadow, "
    "dashboard, move, ...) cannot share a random key: there per_run means 0 (the DBC as "
    "written), so give both sides the same --e2e-key, or the bench run's key to a listener")


def e2e_key_type(text: str) -> int | None:
    """argparse type of ``--e2e-key``: ``per_run`` (None) or an integer 0..65535."""
    if text == PER_RUN:
        return None
    try:
        value = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected {PER_RUN} or an integer 0..{E2E_KEY_MAX}, got {text!r}") from None
    try:
        return check_e2e_key(value)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be 0..{E2E_KEY_MAX} (16 bits), got {text!r}") from None


def add_bus_options(parser: argparse.ArgumentParser, *, arm: bool = True) -> None:
    """python-can's bus arguments (-i/-c/-b/--fd/--data-bitrate/--timing/--bus-kwargs),
    ``-i`` also taking ``auto`` (with a did-you-mean), plus --node-id, --e2e-key,
    --use-python-can-config and (for commands that send) --arm."""
    can.cli.add_bus_arguments(parser, group_title="bus (overrides the config's [bus])")
    for action in parser._actions:
        if action.dest == "interface":
            action.choices = None
            action.type = _interface_type
            action.metavar = "INTERFACE"
            action.help = (f"python-can interface ({', '.join(interface_names())}); default: "
                           "the config's [bus] interface, else auto (vcan0 or an embedded hub)")
    group = parser.add_argument_group("node")
    group.add_argument("--node-id", type=int, default=None, help="axis node id 0..63")
    group.add_argument("--e2e-key", type=e2e_key_type, default=_UNSET, metavar="K|per_run",
                       help=E2E_KEY_HELP)
    group.add_argument("--use-python-can-config", action="store_true",
                       help="fill what neither the command line nor [bus] sets (interface "
                       "when 'auto', channel, bitrate, ...) from python-can's config: "
                       "CAN_* variables, ~/.canrc, can.ini (default: ignored)")
    if arm:
        group.add_argument("--arm", action="store_true", help=ARM_HELP)
    group.add_argument(SETTINGS_OPTION, default=None, help=argparse.SUPPRESS)


def _python_can_config(given: Mapping[str, Any]) -> dict[str, Any]:
    """python-can's own lookup (``can.util.load_config``'s sources and order): ``given``,
    ``can.rc``, ``CAN_*`` variables, then ``~/.canrc`` / ``can.ini``; first value wins."""
    merged: dict[str, Any] = {}
    for source in (dict(given), dict(can.rc), can.util.load_environment_config(),
                   can.util.load_file_config()):
        if "bustype" in source:
            source.setdefault("interface", source.pop("bustype"))
        for key, value in source.items():
            if key not in merged and value is not None:
                merged[key] = can.util.cast_from_string(value) if isinstance(value, str) \
                    else value
    return merged


def _with_python_can_config(settings: BusSettings, explicit: set[str]) -> BusSettings:
    given = {k: getattr(settings, k) for k in _CLI_KEYS if k in explicit}
    if given.get("interface") == AUTO:
        del given["interface"]
    found = _python_can_config(given)
    changes: dict[str, Any] = {}
    for key in _CLI_KEYS:
        if key in found:
            changes[key] = found.pop(key)
    if "interface" in changes:
        changes["interface"] = check_interface_name(
            str(changes["interface"]), "python-can config (CAN_INTERFACE / ~/.canrc)")
    if changes.get("channel") is not None:
        changes["channel"] = str(changes["channel"])
    timing_keys = {"f_clock", "brp", "tseg1", "tseg2", "sjw", "nof_samples"} | {
        k for k in found if k.startswith(("nom_", "data_"))}
    timing = {k: int(found.pop(k)) for k in list(found) if k in timing_keys}
    if timing and "timing" not in explicit:
        changes["timing"] = tuple(sorted(timing.items()))
    found.pop("timing", None)
    kwargs = dict(settings.kwargs)
    for key, value in found.items():
        kwargs.setdefault(key, value)
    changes["kwargs"] = tuple(sorted(kwargs.items()))
    return replace(settings, **changes)


def bus_settings(base: BusSettings, args: argparse.Namespace, *,
                 where: str = "[bus]") -> BusSettings:
    """The one merge: the config's ``[bus]``, the command line over it, then (only with
    ``--use-python-can-config``) python-can's config for what neither set. A child started
    with :func:`settings_argument` gets its parent's result unchanged.

    Raises
    ------
    ConfigError
        Unknown interface (with a did-you-mean), ``--data-bitrate`` without FD, bad timing,
        or a ``--bus-kwargs`` keyword the bus class does not take.
    """
    given_json = getattr(args, "bus_settings", None)
    if given_json:
        return settings_from_json(given_json)
    ns = vars(args)
    changes: dict[str, Any] = {k: ns[k] for k in _CLI_KEYS if k in ns}
    if "timing" in ns:
        changes["timing"] = tuple(sorted(dict(ns["timing"]).items()))
    if "bus_kwargs" in ns:
        changes["kwargs"] = tuple(sorted({**dict(base.kwargs), **ns["bus_kwargs"]}.items()))
    if ns.get("node_id") is not None:
        if not 0 <= ns["node_id"] <= 63:
            raise ConfigError(f"--node-id must be 0..63, got {ns['node_id']}")
        changes["node_id"] = ns["node_id"]
    if ns.get("e2e_key", _UNSET) is not _UNSET:
        changes["e2e_key"] = ns["e2e_key"]
    if ns.get("use_python_can_config"):
        changes["use_python_can_config"] = True
    settings = replace(base, **changes)
    explicit = set(base.given) | set(changes)
    settings = replace(settings, interface=check_interface_name(
        settings.interface, "-i/--interface" if "interface" in changes else f"{where} interface"))
    if settings.use_python_can_config:
        settings = _with_python_can_config(settings, explicit)
    if settings.interface == AUTO and settings.channel is not None:
        resolve_auto(AUTO, settings.channel)  # a channel auto cannot find: refused here
    if settings.data_bitrate is not None and not settings.fd:
        raise ConfigError(f"data bit rate {settings.data_bitrate} bit/s given without CAN FD "
                          "(--fd or [bus] fd = true)")
    if settings.timing:
        make_timing(dict(settings.timing))
    _check_kwargs(settings)
    return settings


def _check_kwargs(settings: BusSettings) -> None:
    if not settings.kwargs:
        return
    interface = settings.interface
    server_class = None
    if interface == AUTO:
        resolved = resolve_auto(AUTO, settings.channel)
        interface = resolved.interface
        if resolved.needs_hub:
            from hil.link.hub_server import HubBus  # noqa: PLC0415

            server_class = HubBus
    check_bus_kwargs(interface, dict(settings.kwargs), server_class=server_class)


def refuse_in_process_bus(settings: BusSettings, what: str) -> None:
    """``virtual`` joins buses of one process only: refuse it at once where another process
    is the peer (the nodes would wait for each other forever)."""
    if settings.interface == "virtual":
        raise ConfigError(
            f"interface 'virtual' connects buses inside one process only, and {what} runs in "
            "separate processes: use interface 'auto' (vcan0 or an embedded hub), "
            "'-i remote -c ws://127.0.0.1:PORT/' of a `hil hub`, or '-i socketcan -c vcan0'")


def require_standalone_bus(settings: BusSettings) -> BusSettings:
    """Resolve ``auto`` for a node started alone (it cannot start a hub its peer would find)."""
    resolved = resolve_auto(settings.interface, settings.channel)
    if resolved.needs_hub:
        raise ConfigError(
            "interface 'auto' found no SocketCAN vcan0 here; a node started alone needs a "
            "shared bus: run `hil hub` and pass the printed `-i remote -c ws://127.0.0.1:PORT/`")
    return replace(settings, interface=resolved.interface, channel=resolved.channel)


def check_armed(settings: BusSettings, bus: can.BusABC | None, armed: bool, what: str) -> None:
    """:func:`hil.link.bus.require_armed` for these settings (bus open, nothing sent yet)."""
    require_armed(settings.interface, settings.channel, bus, armed=armed, what=what)
