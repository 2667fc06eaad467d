"""``hil hub``: run an embedded CAN hub (python-can-remote on 127.0.0.1) until Ctrl-C."""

from __future__ import annotations

import argparse
import signal
import sys
import time
from typing import TYPE_CHECKING

from hil.link.hub import EmbeddedHub

if TYPE_CHECKING:
    from types import FrameType

EPILOG = """\
examples:
  hil hub                      # any free port; prints the channel to use
  hil hub --port 54701
  # then, in other terminals (same PORT):
  hil plant bench_configs/paper_mpc_position_designed.toml -i remote -c ws://127.0.0.1:54701/
  hil firmware bench_configs/paper_mpc_position_designed.toml -i remote -c ws://127.0.0.1:54701/
  python -m can.viewer -i remote -c ws://127.0.0.1:54701/

The hub relays every client's frames to all other clients (a virtual CAN bus shared
by processes); it listens on 127.0.0.1 only.
"""


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil hub``."""
    parser = subparsers.add_parser(
        "hub",
        help="run a standalone CAN hub for separately started processes",
        description="Start python-can-remote's server on 127.0.0.1 (virtual backend) and keep "
        "it running until Ctrl-C, so `hil plant`, `hil firmware`, `hil dashboard` and "
        "python-can tools started separately share one bus.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--port", type=int, default=None, help="TCP port (default: a free port chosen by the OS)"
    )
    parser.add_argument(
        "--server-log",
        default="WARNING",
        choices=("DEBUG", "INFO", "WARNING", "ERROR"),
        help="log level of the hub server (default: %(default)s)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Execute ``hil hub``: 0 after Ctrl-C, 3 if the hub cannot start or dies."""

    def _interrupt(_signum: int, _frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    # Ctrl-C and SIGTERM both stop the hub cleanly (also when started as a background job,
    # where the shell leaves SIGINT ignored).
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    hub = EmbeddedHub(args.port, log_level=args.server_log)
    with hub:
        try:  # a signal right after the first line (a script that read the channel) too
            print(f"hub listening: interface=remote channel={hub.channel}", flush=True)
            print(f"  hil plant CONFIG -i remote -c {hub.channel}")
            print(f"  hil firmware CONFIG -i remote -c {hub.channel}")
            print(f"  hil dashboard CONFIG -i remote -c {hub.channel}")
            print(f"  python -m can.viewer -i remote -c {hub.channel}")
            print("Ctrl-C to stop", flush=True)
            while hub.running:
                time.sleep(0.2)
        except KeyboardInterrupt:
            print("stopping hub", file=sys.stderr)
            return 0
        print(f"error: hub process exited\n{hub.log_text()}", file=sys.stderr)
        return 3
