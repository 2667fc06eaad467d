"""Subprocess entry of the embedded hub: python-can-remote's server, quiet, on a virtual bus.

Run by :class:`hil.link.hub.EmbeddedHub` as ``python -m hil.link.hub_server``. It is the
same :class:`can_remote.RemoteServer` that ``python -m can_remote -i virtual -c hil -H
127.0.0.1 -p PORT`` runs, with three differences that make it safe to embed: logging at
WARNING (``can_remote``'s ``__main__`` forces DEBUG), binding port 0 lets the kernel pick a
free port (no collision race), and it prints ``HUB-READY <port>`` on stdout once it
listens. It exits on SIGTERM/SIGINT and when its stdin reaches EOF (the parent died).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import signal
import sys
import threading
from typing import TYPE_CHECKING, Any

import can.interfaces
from can.bus import CanProtocol
from can.interfaces.virtual import VirtualBus

from hil.link.identity import HUB_IDENTITY

if TYPE_CHECKING:
    from collections.abc import Sequence
    from types import FrameType

READY_TOKEN = "HUB-READY"
HUB_INTERFACE = "hil_hub"
"""python-can interface name of :class:`HubBus`, registered in the server process only."""


class HubBus(VirtualBus):
    """The server side of each hub client: python-can's ``virtual`` bus that says what it is.

    Every client of a python-can-remote server gets a bus built from the client's own options
    (``bitrate``, ``fd``, ``data_bitrate``, ``timing``, ``--bus-kwargs``). This one keeps
    them and reports them in ``channel_info``, which the client reads back: it starts with
    :data:`hil.link.identity.HUB_IDENTITY`, so the arming check can tell the bench's own hub from a
    server fronting a real adapter. Unknown keywords raise (python-can's ``VirtualBus`` would
    swallow them); ``single_handle``, which python-can's own tools (``can.logger``,
    ``can.viewer``) always pass, means nothing on a virtual channel and is taken.
    """

    def __init__(
        self,
        channel: str = "hil",
        *,
        receive_own_messages: bool = False,
        rx_queue_size: int = 0,
        preserve_timestamps: bool = False,
        bitrate: int | None = None,
        fd: bool = False,
        data_bitrate: int | None = None,
        timing: dict[str, int] | None = None,
        can_filters: Any = None,
        single_handle: bool = False,  # python-can's can.logger and can.viewer pass it
    ) -> None:
        super().__init__(channel, receive_own_messages=receive_own_messages,
                         rx_queue_size=rx_queue_size, preserve_timestamps=preserve_timestamps,
                         protocol=CanProtocol.CAN_FD if fd else CanProtocol.CAN_20,
                         can_filters=can_filters)
        timing_text = "/".join(f"{a}:{b}" for a, b in dict(timing or {}).items())
        self.hub_options: dict[str, object] = {
            "bitrate": bitrate, "fd": fd, "data_bitrate": data_bitrate,
            "timing": timing_text or None, "receive_own_messages": receive_own_messages,
            "rx_queue_size": rx_queue_size, "preserve_timestamps": preserve_timestamps}
        shown = ", ".join(f"{k}={v}" for k, v in self.hub_options.items()
                          if v not in (None, False, 0))
        self.channel_info = (f"{HUB_IDENTITY} (virtual channel {channel}, "
                             f"{self.protocol.name}{', ' + shown if shown else ''})")


def hub_options(channel_info: str) -> dict[str, str]:
    """The options a hub client's server-side bus reports in its ``channel_info``.

    Examples
    --------
    >>> hub_options("hil embedded hub (virtual channel hil, CAN_FD, fd=True) on ws://x/")
    {'protocol': 'CAN_FD', 'fd': 'True'}
    """
    if not channel_info.startswith(HUB_IDENTITY) or "(" not in channel_info:
        return {}
    inner = channel_info.split("(", 1)[1].rsplit(")", 1)[0]
    parts = [p.strip() for p in inner.split(", ")]
    out = {"protocol": parts[1]} if len(parts) > 1 else {}
    for part in parts[2:]:
        key, _, value = part.partition("=")
        out[key] = value
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Serve until terminated; return the exit code."""
    parser = argparse.ArgumentParser(prog="python -m hil.link.hub_server")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=0, help="0 = any free port")
    parser.add_argument("--channel", default="hil", help="virtual channel name")
    parser.add_argument("--log-level", default="WARNING")
    parser.add_argument("--watch-stdin", action="store_true", help="exit when stdin closes")
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level, format="hub %(levelname)s %(name)s: %(message)s")

    from can_remote import RemoteServer  # noqa: PLC0415  (after logging is set up)

    can.interfaces.BACKENDS[HUB_INTERFACE] = (__name__ if __name__ != "__main__"
                                              else "hil.link.hub_server", "HubBus")
    try:
        server = RemoteServer(
            args.host, args.port, interface=HUB_INTERFACE, channel=args.channel,
            ignore_config=True
        )
    except OSError as exc:
        sys.stderr.write(f"cannot listen on {args.host}:{args.port}: {exc}\n")
        sys.stderr.flush()
        return 3

    def _stop(_signum: int, _frame: FrameType | None) -> None:
        # once: a second SIGTERM (the stdin watch and the parent both asking) must not
        # interrupt the shutdown the first one started
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _stop)
    if args.watch_stdin:

        def _watch() -> None:
            # the raw descriptor, not sys.stdin.buffer: a daemon thread blocked in the
            # buffered reader holds its lock, and interpreter shutdown then waits 1 s for it
            with contextlib.suppress(OSError):
                while os.read(0, 4096):
                    pass
            os.kill(os.getpid(), signal.SIGTERM)

        threading.Thread(target=_watch, name="hub-stdin-watch", daemon=True).start()
    try:  # a stop may come as soon as the parent has read the token, still inside write
        sys.stdout.write(f"{READY_TOKEN} {server.server_port}\n")
        sys.stdout.flush()
        server.serve_forever(poll_interval=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
