"""Opening the bus a :class:`~hil.config.BusSettings` describes (shared by every node)."""

from __future__ import annotations

import json
from dataclasses import asdict, fields
from typing import TYPE_CHECKING, Any

from hil.config import BusSettings
from hil.errors import ConfigError
from hil.link.bus import make_timing, open_bus, require_armed

if TYPE_CHECKING:
    import can

SETTINGS_OPTION = "--bus-settings"
"""Hidden option: the merged settings as JSON, how ``hil bench``/``hil probe`` start nodes."""


def open_settings_bus(settings: BusSettings, **extra: Any) -> can.BusABC:
    """Open the bus of ``settings``, every option included (``bitrate``, ``fd``,
    ``data_bitrate``, ``timing``, ``kwargs``). python-can's config files are not read here:
    the settings are already merged (see :func:`hil.cli.busargs.bus_settings`)."""
    timing = make_timing(dict(settings.timing)) if settings.timing else None
    return open_bus(
        settings.interface, settings.channel,
        bitrate=settings.bitrate,
        fd=settings.fd,
        data_bitrate=settings.data_bitrate,
        timing=timing,
        **{**dict(settings.kwargs), **extra},
    )


def settings_to_json(settings: BusSettings) -> str:
    """The settings as one JSON argument (what :func:`settings_argument` passes on)."""
    return json.dumps(asdict(settings), separators=(",", ":"))


def settings_from_json(text: str) -> BusSettings:
    """Inverse of :func:`settings_to_json`.

    Raises
    ------
    ConfigError
        Not a settings object.
    """
    try:
        data = json.loads(text)
        values = {f.name: data[f.name] for f in fields(BusSettings) if f.name in data}
        for key in ("timing", "kwargs"):
            values[key] = tuple((str(k), v) for k, v in values.get(key, ()))
        values["given"] = tuple(values.get("given", ()))
        return BusSettings(**values)
    except (ValueError, TypeError, KeyError) as exc:
        raise ConfigError(f"{SETTINGS_OPTION}: not bus settings: {exc}") from exc


def settings_argument(settings: BusSettings) -> list[str]:
    """Command-line arguments that give a child process exactly ``settings``."""
    return [SETTINGS_OPTION, settings_to_json(settings)]


def open_armed_bus(settings: BusSettings, *, armed: bool, what: str) -> can.BusABC:
    """Open the bus of ``settings`` for a command that sends ``what``, through the one
    interlock (:func:`hil.link.bus.require_armed`): SocketCAN and adapters are judged before
    opening (the kernel's link kind, the interface), ``remote`` right after connecting (the
    server's own account), and nothing has been sent when it refuses. Every sending command
    (bench, plant, firmware, probe, and a future replay to a bus or ``hil move``) opens its
    bus here.

    Raises
    ------
    ConfigError
        Not armed on a bus that is not virtual by its own account (exit 2).
    """
    if settings.interface != "remote":
        require_armed(settings.interface, settings.channel, None, armed=armed, what=what)
    bus = open_settings_bus(settings)
    if settings.interface == "remote":
        try:
            require_armed(settings.interface, settings.channel, bus, armed=armed, what=what)
        except BaseException:
            bus.shutdown()
            raise
    return bus
