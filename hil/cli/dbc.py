"""``hil dbc``: the bench's DBC for another node id, for generic CAN tools."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hil.errors import ConfigError
from hil.link.dbc_node import dbc_for_node

EPILOG = """\
examples:
  hil dbc --node-id 3 --out node3.dbc
  cantools decode node3.dbc < candump.log
  python -m cantools monitor -c vcan0 node3.dbc
  hil dbc --node-id 3 | cantools dump /dev/stdin

identifiers become node_id << 5 | cmd; E2E DataIDs (the CAN ID, or (CAN ID + counter) mod
256 for profile 2) follow, and the comments stating them are rewritten. The layouts are the
shipped DBC's.
"""


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil dbc``."""
    parser = subparsers.add_parser(
        "dbc", help="write the DBC for another node id",
        description="Write dbc/hil_pmsm.dbc with every frame moved to node id N, so "
        "cantools, can.viewer and Vector tools decode that axis without masks.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--node-id", type=int, required=True, metavar="N",
                        help="axis node id 0..63")
    parser.add_argument("--dbc", type=Path, default=None, metavar="FILE",
                        help="source DBC (default: the bench's)")
    parser.add_argument("--out", type=Path, default=None, metavar="FILE",
                        help="output file (default: stdout)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Execute ``hil dbc``."""
    text = dbc_for_node(args.node_id, args.dbc)
    if args.out is None:
        sys.stdout.write(text)
        return 0
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_name(args.out.name + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(args.out)
    except OSError as exc:
        raise ConfigError(f"--out {args.out}: {exc}") from exc
    print(f"wrote {args.out} (node {args.node_id})", file=sys.stderr)
    return 0
