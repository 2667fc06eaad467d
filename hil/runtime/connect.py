"""Opening the bus a :class:`~hil.config.BusSettings` describes (shared by every node)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from hil.link.bus import is_virtual, open_bus

if TYPE_CHECKING:
    import can

    from hil.config import BusSettings


def open_settings_bus(settings: BusSettings, **extra: Any) -> can.BusABC:
    """Open the bus of ``settings`` (bit rates only for physical interfaces)."""
    virtual = is_virtual(settings.interface, settings.channel)
    return open_bus(
        settings.interface, settings.channel,
        bitrate=None if virtual else settings.bitrate,
        fd=settings.fd,
        data_bitrate=None if virtual else settings.data_bitrate,
        use_python_can_config=settings.use_python_can_config,
        **extra,
    )
