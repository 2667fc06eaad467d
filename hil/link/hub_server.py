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
import logging
import os
import signal
import sys
import threading
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Sequence
    from types import FrameType

READY_TOKEN = "HUB-READY"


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

    try:
        server = RemoteServer(
            args.host, args.port, interface="virtual", channel=args.channel, ignore_config=True
        )
    except OSError as exc:
        sys.stderr.write(f"cannot listen on {args.host}:{args.port}: {exc}\n")
        sys.stderr.flush()
        return 3

    def _stop(_signum: int, _frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _stop)
    if args.watch_stdin:

        def _watch() -> None:
            sys.stdin.buffer.read()  # returns at EOF
            os.kill(os.getpid(), signal.SIGTERM)

        threading.Thread(target=_watch, name="hub-stdin-watch", daemon=True).start()
    sys.stdout.write(f"{READY_TOKEN} {server.server_port}\n")
    sys.stdout.flush()
    try:
        server.serve_forever(poll_interval=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
