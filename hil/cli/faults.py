"""``hil faults``: the fault kinds and their parameters, and the measured fault matrix."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hil.config import BenchConfig
from hil.faults.matrix import RUN_S, matrix_markdown, matrix_rows
from hil.faults.physical import supported
from hil.faults.schedule import COMMON_KEYS, KINDS, FaultClass

EPILOG = """\
examples:
  hil faults --list
  hil faults --matrix
  hil faults --matrix bench_configs/paper_foc.toml --out runs/fault_matrix.md

--matrix injects one representative fault of every kind into a short offline run of CONFIG
(the frame-level twin of a lockstep bench run) and prints the table fault -> modes ->
detected by -> reaction -> measured time to the safe state (markdown; README "Faults").
Schedules are written as --fault KIND@START_S[+DURATION_S][:k=v,...] on hil simulate and
hil bench, as [[faults]] tables in a --faults FILE, or as [[scenario.faults]] in a config.
"""

DEFAULT_CONFIG = "bench_configs/paper_mpc_position_designed.toml"


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil faults``."""
    parser = subparsers.add_parser(
        "faults", help="fault kinds, parameters and the measured fault matrix",
        description="List the injectable fault kinds, or measure the fault matrix.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("config", nargs="?", default=DEFAULT_CONFIG, metavar="CONFIG",
                        help="config the matrix runs (default: %(default)s)")
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--list", action="store_true", help="kinds, parameters and modes")
    what.add_argument("--matrix", action="store_true",
                      help=f"measure the fault matrix ({RUN_S * 1e3:.0f} ms runs)")
    parser.add_argument("--out", type=Path, default=None, metavar="FILE",
                        help="also write the matrix (markdown) to FILE")
    parser.set_defaults(func=run)


def _list() -> str:
    lines = []
    for fault_class in FaultClass:
        lines.append(f"{fault_class.value}:")
        for kind, spec in KINDS.items():
            if spec.fault_class is not fault_class:
                continue
            modes = ", ".join(m.value for m in spec.modes)
            state = "" if supported(kind) else "  [not implemented by this plant yet]"
            lines.append(f"  {kind.value:15s} {spec.doc} ({modes}){state}")
            for name, p in spec.params.items():
                default = "required" if p.required else f"default {p.default!r}"
                choices = f", one of {'/'.join(p.choices)}" if p.choices else ""
                lines.append(f"      {name}: {p.doc or p.kind.__name__} ({default}{choices})")
            if spec.one_of:
                lines.append(f"      (exactly one of {' or '.join(spec.one_of)})")
    lines.append(f"every entry: {', '.join(COMMON_KEYS)} (simulated seconds; no duration_s = "
                 "to the end) + the parameters above")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Execute ``hil faults``."""
    if args.list:
        print(_list())
        return 0
    from hil.runtime.offline import simulate  # noqa: PLC0415

    config = BenchConfig.from_toml(args.config)
    rows = matrix_rows(config, simulate=simulate, supported=supported)
    command = f"hil faults --matrix {args.config}" if args.config != DEFAULT_CONFIG else (
        "hil faults --matrix")
    table = matrix_markdown(rows, command)
    print(table, end="")
    if args.out is not None:
        try:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(table, encoding="utf-8")
        except OSError as exc:
            print(f"error: cannot write {args.out}: {exc.strerror or exc}", file=sys.stderr)
            return 2
    return 0
