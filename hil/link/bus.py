"""Bus factory: python-can buses from the bench's ``[bus]`` settings.

Only :func:`open_bus` creates ``can.BusABC`` objects; everything else gets the bus
injected. ``ignore_config=True`` unless the user opts in to python-can's config files
(``~/.canrc``, ``CAN_*`` environment variables), so a bench run is reproducible.

``interface = "auto"`` (SPEC §4): SocketCAN ``vcan0`` when the kernel has it, otherwise an
embedded python-can-remote hub (:class:`hil.link.hub.EmbeddedHub`) that the caller starts;
see :func:`resolve_auto` and :func:`transport`.
"""

from __future__ import annotations

import contextlib
import enum
import logging
import socket
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import urlparse

import can

from hil.errors import TransportError

if TYPE_CHECKING:
    from collections.abc import Iterator

logger = logging.getLogger(__name__)

AUTO = "auto"
VCAN_CHANNEL = "vcan0"
LOCAL_HOSTS = frozenset({"127.0.0.1", "localhost", "::1", "[::1]"})


def socketcan_available(channel: str = VCAN_CHANNEL) -> bool:
    """True when the kernel has SocketCAN (an ``AF_CAN`` socket opens) and ``channel`` exists."""
    af_can = getattr(socket, "AF_CAN", None)
    if af_can is None:
        return False
    try:
        sock = socket.socket(af_can, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError:
        return False
    sock.close()
    return Path("/sys/class/net", channel).exists()


def is_virtual(interface: str, channel: str | None) -> bool:
    """True for buses that cannot reach hardware: ``virtual``, ``socketcan`` on ``vcan*``,
    and ``remote`` on a hub at localhost (the embedded hub serves a ``virtual`` channel).

    Everything else (including ``udp_multicast``, which leaves the machine) counts as
    physical and needs ``--arm`` before anything is energised.

    Example
    -------
    >>> is_virtual("remote", "ws://127.0.0.1:54701/"), is_virtual("socketcan", "can0")
    (True, False)
    """
    if interface == "virtual":
        return True
    if interface == "socketcan":
        return channel is not None and str(channel).startswith("vcan")
    if interface == "remote" and channel is not None:
        url = channel if "://" in channel else f"ws://{channel}"
        host = urlparse(url).hostname
        return host is not None and host in LOCAL_HOSTS
    return False


class TransportKind(enum.Enum):
    """How ``auto`` was resolved."""

    EXPLICIT = "explicit"
    """The config named an interface."""
    SOCKETCAN_VCAN = "socketcan-vcan"
    """``auto``: kernel SocketCAN with vcan0."""
    EMBEDDED_HUB = "embedded-hub"
    """``auto``: no SocketCAN; an embedded python-can-remote hub is needed."""


@dataclass(frozen=True, slots=True, kw_only=True)
class ResolvedBus:
    """Where processes should connect. ``channel`` is None while a hub is still needed."""

    interface: str
    channel: str | None
    kind: TransportKind
    reason: str
    hub_pid: int | None = None
    """Process id of the embedded hub serving ``channel`` (None: no embedded hub)."""

    @property
    def needs_hub(self) -> bool:
        """True when the caller must start an :class:`~hil.link.hub.EmbeddedHub`."""
        return self.kind is TransportKind.EMBEDDED_HUB and self.channel is None


def resolve_auto(interface: str = AUTO, channel: str | None = None) -> ResolvedBus:
    """Resolve ``interface``/``channel``; ``auto`` becomes vcan0 or an embedded hub.

    Example
    -------
    >>> resolve_auto("virtual", "x").interface
    'virtual'
    """
    if interface != AUTO:
        return ResolvedBus(
            interface=interface, channel=channel, kind=TransportKind.EXPLICIT, reason="configured"
        )
    if socketcan_available(channel or VCAN_CHANNEL):
        return ResolvedBus(
            interface="socketcan",
            channel=channel or VCAN_CHANNEL,
            kind=TransportKind.SOCKETCAN_VCAN,
            reason=f"kernel SocketCAN with {channel or VCAN_CHANNEL}",
        )
    return ResolvedBus(
        interface="remote",
        channel=None,
        kind=TransportKind.EMBEDDED_HUB,
        reason="no SocketCAN vcan0 in this kernel: embedded python-can-remote hub on 127.0.0.1",
    )


@contextlib.contextmanager
def transport(interface: str = AUTO, channel: str | None = None) -> Iterator[ResolvedBus]:
    """Resolve the transport and, when ``auto`` needs one, run an embedded hub meanwhile.

    Yields a :class:`ResolvedBus` whose ``channel`` is set (the hub's URL if one was started).

    Example
    -------
    >>> with transport("virtual", "demo") as t:
    ...     t.interface, t.channel
    ('virtual', 'demo')
    """
    resolved = resolve_auto(interface, channel)
    if not resolved.needs_hub:
        logger.info("bus: %s %s (%s)", resolved.interface, resolved.channel, resolved.reason)
        yield resolved
        return
    from hil.link.hub import EmbeddedHub  # noqa: PLC0415  (hub pulls in subprocess)

    with EmbeddedHub() as hub:
        logger.info("bus: remote %s (%s)", hub.channel, resolved.reason)
        yield ResolvedBus(
            interface="remote", channel=hub.channel, kind=resolved.kind, reason=resolved.reason,
            hub_pid=hub.pid,
        )


def _hint(interface: str, channel: str | None, exc: BaseException) -> str:
    if interface == "socketcan" and not socketcan_available(channel or VCAN_CHANNEL):
        return (
            " (this kernel has no SocketCAN or no such interface; use interface 'auto' or "
            "start `hil hub` and use interface 'remote')"
        )
    if interface == "remote":
        if isinstance(exc, ConnectionRefusedError) or "refused" in str(exc).lower():
            return f" (no hub listening at {channel}; start one with `hil hub`)"
        return " (is a `hil hub` running at that address?)"
    if isinstance(exc, NotImplementedError | ImportError):
        return " (unknown interface or its driver is not installed)"
    return ""


def open_bus(
    interface: str,
    channel: str | None,
    *,
    bitrate: int | None = None,
    fd: bool = False,
    data_bitrate: int | None = None,
    use_python_can_config: bool = False,
    **kwargs: Any,
) -> can.BusABC:
    """Open a python-can bus.

    Parameters
    ----------
    interface : str
        python-can interface name (``virtual``, ``remote``, ``socketcan``, ``pcan``, ...)
        or ``auto`` (only resolvable here to vcan0; with a hub use :func:`transport`).
    channel : str or None
        Interface channel (``ws://127.0.0.1:PORT/`` for the hub, ``vcan0``, ...).
    bitrate, fd, data_bitrate :
        Passed on when set (bit/s); ``data_bitrate`` only with ``fd``.
    use_python_can_config : bool
        Let python-can merge its config files and ``CAN_*`` variables (default: ignore them).
    **kwargs :
        Further interface-specific options.

    Raises
    ------
    TransportError
        The bus cannot be opened; the message says which and suggests a fix.

    Example
    -------
    >>> bus = open_bus("virtual", "doc")
    >>> bus.shutdown()
    """
    if interface == AUTO:
        resolved = resolve_auto(interface, channel)
        if resolved.needs_hub:
            raise TransportError(
                "interface 'auto' needs an embedded hub here (no SocketCAN): use "
                "hil.link.bus.transport() or start `hil hub` and use interface 'remote'"
            )
        interface, channel = resolved.interface, resolved.channel
    options: dict[str, Any] = dict(kwargs)
    if bitrate is not None:
        options["bitrate"] = bitrate
    if fd:
        options["fd"] = True
        if data_bitrate is not None:
            options["data_bitrate"] = data_bitrate
    elif data_bitrate is not None:
        raise TransportError("data_bitrate is set but fd is false")
    try:
        bus = can.Bus(
            channel=channel,
            interface=interface,
            ignore_config=not use_python_can_config,
            **options,
        )
    except (can.CanError, OSError, ValueError, ImportError, TypeError, NotImplementedError) as exc:
        raise TransportError(
            f"cannot open CAN bus interface={interface!r} channel={channel!r}: "
            f"{exc}{_hint(interface, channel, exc)}"
        ) from exc
    logger.debug("opened %s", bus.channel_info)
    return bus


def make_message(frame_id: int, data: bytes, *, fd: bool = False) -> can.Message:
    """A python-can message for an encoded frame (standard id; FD with bit-rate switch)."""
    return can.Message(
        arbitration_id=frame_id,
        data=data,
        is_extended_id=False,
        is_fd=fd,
        bitrate_switch=fd,
    )


def shutdown_quietly(bus: can.BusABC) -> None:
    """Shut ``bus`` down; a connection already lost (hub killed) is no error here.

    A failed shutdown is marked done anyway, so python-can does not retry it (and print
    a traceback) when the object is collected.
    """
    try:
        bus.shutdown()
    except Exception:  # the transport is gone: nothing left to close
        logger.debug("bus shutdown failed (connection already lost)", exc_info=True)
        with contextlib.suppress(AttributeError):
            bus._is_shutdown = True
