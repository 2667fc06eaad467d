"""Bus factory: python-can buses from the bench's ``[bus]`` settings.

Only :func:`open_bus` creates ``can.BusABC`` objects; everything else gets the bus
injected. ``ignore_config=True`` unless the user opts in to python-can's config files
(``~/.canrc``, ``CAN_*`` environment variables), so a bench run is reproducible.

``interface = "auto"`` (docs/design/spec.md §4): SocketCAN ``vcan0`` when the kernel has it,
otherwise an
embedded python-can-remote hub (:class:`hil.link.hub.EmbeddedHub`) that the caller starts;
see :func:`resolve_auto` and :func:`transport`.
"""

from __future__ import annotations

import contextlib
import difflib
import enum
import importlib
import inspect
import logging
import socket
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import urlparse

import can

from hil.errors import ConfigError, TransportError
from hil.link.hub import EmbeddedHub
from hil.link.identity import HUB_IDENTITY
from hil.link.netlink import link_kind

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
    """True for bus *names* that look virtual: ``virtual``, ``socketcan`` on ``vcan*``,
    ``remote`` on localhost. For displays and bit-rate budgets only: arming never goes by
    names (a server on 127.0.0.1 can front a real adapter, a ``vcan5`` can be anything);
    it asks the bus what it is, see :func:`identify_bus` and :func:`require_armed`.

    Examples
    --------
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

    Examples
    --------
    >>> resolve_auto("virtual", "x").interface
    'virtual'
    """
    if interface != AUTO:
        return ResolvedBus(
            interface=interface, channel=channel, kind=TransportKind.EXPLICIT, reason="configured"
        )
    if channel is not None and "://" in channel:
        return ResolvedBus(interface="remote", channel=channel, kind=TransportKind.EXPLICIT,
                           reason="auto: a ws:// channel is a python-can-remote server")
    if socketcan_available(channel or VCAN_CHANNEL):
        return ResolvedBus(
            interface="socketcan",
            channel=channel or VCAN_CHANNEL,
            kind=TransportKind.SOCKETCAN_VCAN,
            reason=f"kernel SocketCAN with {channel or VCAN_CHANNEL}",
        )
    if channel is not None:
        raise ConfigError(
            f"interface 'auto' with channel {channel!r}: this kernel has no SocketCAN "
            f"interface {channel!r}; name the interface too (-i socketcan/pcan/...), or drop "
            "the channel to run on an embedded hub")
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

    Examples
    --------
    >>> with transport("virtual", "demo") as t:
    ...     t.interface, t.channel
    ('virtual', 'demo')
    """
    resolved = resolve_auto(interface, channel)
    if not resolved.needs_hub:
        logger.info("bus: %s %s (%s)", resolved.interface, resolved.channel, resolved.reason)
        yield resolved
        return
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
    timing: can.BitTiming | can.BitTimingFd | None = None,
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
    bitrate, fd, data_bitrate, timing :
        Passed on when set (bit/s, a python-can bit timing); ``data_bitrate`` only with
        ``fd``.
    use_python_can_config : bool
        Let python-can merge its config files and ``CAN_*`` variables (default: ignore them).
    **kwargs :
        Further interface-specific options.

    Raises
    ------
    TransportError
        The bus cannot be opened; the message says which and suggests a fix.

    Examples
    --------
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
    if timing is not None:
        # python-can-remote sends its options as JSON: the server rebuilds the timing
        options["timing"] = dict(timing) if interface == "remote" else timing
    try:
        bus = can.Bus(
            channel=channel,
            interface=interface,
            ignore_config=not use_python_can_config,
            **options,
        )
    except Exception as exc:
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
# --------------------------------------------------------------------------- names
def interface_names() -> list[str]:
    """Interface names a user may type: python-can's ``VALID_INTERFACES`` plus ``auto``."""
    return sorted({*can.VALID_INTERFACES, AUTO})


def check_interface_name(name: str, where: str) -> str:
    """``name`` if python-can knows it (or ``auto``); else a ConfigError with a did-you-mean.

    Examples
    --------
    >>> check_interface_name("socketcan", "[bus] interface")
    'socketcan'
    """
    names = interface_names()
    if name in names:
        return name
    close = difflib.get_close_matches(name.lower(), names, n=1, cutoff=0.6)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise ConfigError(f"{where}: unknown CAN interface {name!r}{hint} "
                      f"(python-can knows: {', '.join(names)})")


def bus_class(interface: str) -> type[can.BusABC] | None:
    """The python-can bus class of ``interface`` (None when its module cannot be imported)."""
    backend = can.interfaces.BACKENDS.get(interface)
    if backend is None:
        return None
    module_name, class_name = backend
    try:
        module = importlib.import_module(module_name)
    except Exception:
        return None
    cls = getattr(module, class_name, None)
    return cls if isinstance(cls, type) else None


GENERIC_OPTIONS = frozenset({"bitrate", "fd", "data_bitrate", "timing", "can_filters"})
"""Options ``hil`` itself passes to every bus (from ``-b``/``--fd``/... and ``[bus]``)."""


def accepted_kwargs(cls: type[Any]) -> frozenset[str] | None:
    """Keyword names ``cls.__init__`` names explicitly (None when it names none to check)."""
    try:
        sig = inspect.signature(cls.__init__)
    except (TypeError, ValueError):
        return None
    names = {p.name for p in sig.parameters.values()
             if p.kind in {p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY}} - {"self", "channel"}
    return frozenset(names)


def check_bus_kwargs(interface: str, kwargs: dict[str, Any], *,
                     server_class: type[Any] | None = None) -> None:
    """Refuse ``--bus-kwargs`` the interface's bus class does not name (python-can's
    classes swallow unknown keywords in ``**kwargs``: ``bogus=1`` would do nothing).

    For ``remote`` the options go to the server's bus; ``server_class`` is that class when
    known (the embedded hub's), otherwise the server itself decides.

    Raises
    ------
    ConfigError
        A keyword the bus class does not take, naming those it does.
    """
    if not kwargs:
        return
    cls = server_class if interface == "remote" and server_class is not None else (
        bus_class(interface) if interface != "remote" else None)
    if cls is None:
        return
    names = accepted_kwargs(cls)
    if names is None:
        return
    unknown = sorted(set(kwargs) - names - GENERIC_OPTIONS)
    if unknown:
        raise ConfigError(
            f"--bus-kwargs / [bus] kwargs: {', '.join(unknown)} not taken by {cls.__name__} "
            f"(interface {interface!r}); it takes: {', '.join(sorted(names)) or 'none'}")


def make_timing(values: dict[str, int]) -> can.BitTiming | can.BitTimingFd:
    """A python-can bit timing from ``f_clock=... brp=...`` (classic) or ``nom_*``/``data_*``
    (FD) values, as ``--timing`` takes them.

    Raises
    ------
    ConfigError
        Missing or inconsistent timing values.
    """
    try:
        if any(k.startswith(("nom_", "data_")) for k in values):
            return can.BitTimingFd(**values)  # type: ignore[arg-type]
        return can.BitTiming(**values)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"bus timing {values}: {exc}") from exc


# --------------------------------------------------------------------------- arming


class BusKind(enum.Enum):
    """What a bus is, by its own account (not by its name)."""

    VIRTUAL = "virtual"
    """python-can's in-process ``virtual`` bus."""
    EMBEDDED_HUB = "embedded-hub"
    """A python-can-remote server whose bus says it is the bench's embedded (virtual) hub."""
    VCAN = "vcan"
    """SocketCAN on a link the kernel calls ``vcan``."""
    PHYSICAL = "physical"
    """Anything else: it may reach a real drive."""


@dataclass(frozen=True, slots=True)
class BusIdentity:
    """A bus's kind and the evidence for it (shown when arming is refused)."""

    kind: BusKind
    evidence: str

    @property
    def virtual(self) -> bool:
        """True when nothing sent on this bus can reach hardware."""
        return self.kind is not BusKind.PHYSICAL


def identify_bus(interface: str, channel: str | None,
                 bus: can.BusABC | None = None) -> BusIdentity:
    """Ask the bus what it is.

    ``remote``: the server's reported ``channel_info`` (read from ``bus``, an open
    ``RemoteBus``): only the embedded hub's identity counts as virtual. ``socketcan``: the
    kernel's link kind of ``channel`` (only ``vcan`` is virtual). ``virtual``: virtual.
    Everything else is physical.

    Examples
    --------
    >>> identify_bus("virtual", "x").virtual, identify_bus("pcan", "PCAN_USBBUS1").kind.value
    (True, 'physical')
    """
    if interface == "virtual":
        return BusIdentity(BusKind.VIRTUAL, "python-can virtual bus (one process)")
    if interface == "remote":
        info = str(getattr(bus, "channel_info", "")) if bus is not None else ""
        if not info:
            return BusIdentity(BusKind.PHYSICAL, "remote server not asked (bus not open)")
        if info.startswith(HUB_IDENTITY):
            return BusIdentity(BusKind.EMBEDDED_HUB, f"server reports {info!r}")
        return BusIdentity(BusKind.PHYSICAL, f"server reports {info!r}, not the embedded hub")
    if interface == "socketcan" and channel:
        kind = link_kind(str(channel))
        if kind == "vcan":
            return BusIdentity(BusKind.VCAN, f"kernel link kind of {channel} is 'vcan'")
        if kind is None:
            return BusIdentity(BusKind.PHYSICAL, f"kernel has no link {channel}")
        return BusIdentity(BusKind.PHYSICAL,
                           f"kernel link kind of {channel} is {kind or 'none'!r}, not 'vcan'")
    return BusIdentity(BusKind.PHYSICAL, f"interface {interface!r} drives an adapter")


def require_armed(interface: str, channel: str | None, bus: can.BusABC | None, *,
                  armed: bool, what: str) -> BusIdentity:
    """The one interlock of every command that sends: refuse (ConfigError, exit 2) to send
    ``what`` on a bus that is not virtual by its own account unless ``armed``.

    Call it after opening the bus (``remote`` needs the server's answer) and before the
    first frame. ``hil bench``, ``hil plant``, ``hil firmware``, ``hil probe`` use it, and so
    must anything new that puts frames on a bus (replay to a bus, ``hil move``).

    Raises
    ------
    ConfigError
        Not armed on a physical bus; the message says what the bus reported.
    """
    identity = identify_bus(interface, channel, bus)
    if not identity.virtual and not armed:
        raise ConfigError(
            f"{interface} {channel or ''} is not a virtual bus ({identity.evidence}): {what} "
            "would reach real hardware. Re-run with --arm once the drive is safe to energise.")
    logger.info("bus %s %s: %s (%s)%s", interface, channel, identity.kind.value,
                identity.evidence, ", armed" if armed and not identity.virtual else "")
    return identity
