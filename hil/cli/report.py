"""``hil report``: one self-contained index.html from run directories and/or recordings."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hil.cli.busargs import e2e_key_type
from hil.cli.recover import killed_run
from hil.errors import ConfigError
from hil.report.campaign import is_campaign_dir, write_campaign_report
from hil.store.files import prepare_out_dir

EPILOG = """\
examples:
  hil report runs/bench --out runs/report
  hil report runs/sim runs/bench runs/rt --out runs/compare_report     # overlaid
  hil report runs/b/bus.asc --out runs/from_recording                  # decoded with the DBC
  hil report runs/b runs/b/bus.blf --node-id 1 --out runs/both
  hil report runs/smoke                                                # a campaign

Each input is a run directory (hil simulate / hil bench --out: trace.npz, metrics.json, and
timing.json, shadow.json when present) or a recording (hil bench --log, any python-can
format). Writes REPORT/index.html: one file, figures embedded as data URIs (mail it, attach
it to CI), with the paper-style plots, tracking errors, T̂_l against T_l, latency
histograms, the fault timeline and the tables; several inputs are overlaid. A campaign's
folder (hil campaign --out DIR) gives its summary instead: the pass matrix, the worst
cases and every cell linked to its run (REPORT defaults to DIR). Exit 2 for an
unreadable input.
"""


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil report``."""
    parser = subparsers.add_parser(
        "report", help="one self-contained HTML report of runs and recordings",
        description="Draw one self-contained REPORT/index.html from run directories and/or "
        "bus recordings (several overlaid).",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("inputs", nargs="+", metavar="RUN_DIR_OR_RECORDING",
                        help="run directories and/or recordings")
    parser.add_argument("--out", default=None, metavar="REPORT",
                        help="directory for index.html (required, except for one campaign "
                        "folder: default that folder)")
    parser.add_argument("--node-id", type=int, default=1,
                        help="axis node id of the frames in recordings (default: %(default)s)")
    parser.add_argument("--e2e-key", type=e2e_key_type, default=None, metavar="K",
                        help="E2E key of the recordings' frames (0..65535; default: the "
                        "e2e_key of the manifest.json next to each recording, else 0)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Execute ``hil report``."""
    from hil.report.html import write_report  # noqa: PLC0415  (matplotlib: only here)
    from hil.report.sources import load_source  # noqa: PLC0415

    if not 0 <= args.node_id <= 63:
        raise ConfigError(f"--node-id must be 0..63, got {args.node_id}")
    recovered = [Path(p) for p in args.inputs if killed_run(Path(p)) is not None]
    for folder in recovered:  # a killed `hil bench`: its outputs first (hil bench --recover)
        from hil.cli.bench import recover_killed  # noqa: PLC0415

        recover_killed(folder)
        print(f"report: {folder}: the bench was killed; outputs assembled from its node "
              "files (ended_by killed)", file=sys.stderr)
    if args.out is None and len(args.inputs) == 1 and recovered:
        args.out = str(recovered[0])
    if len(args.inputs) == 1 and is_campaign_dir(Path(args.inputs[0])):
        folder = Path(args.inputs[0])
        page = write_campaign_report(folder, prepare_out_dir(args.out or folder))
        print(f"report: {page} (campaign summary)", file=sys.stdout)
        return 0
    if args.out is None:
        raise ConfigError("--out REPORT is required (except for one campaign folder)")
    runs = [load_source(path, node_id=args.node_id, e2e_key=args.e2e_key)
            for path in args.inputs]
    labels: dict[str, int] = {}
    for i, r in enumerate(runs):  # two inputs named alike get told apart
        n = labels.get(r.label, 0)
        labels[r.label] = n + 1
        if n:
            from dataclasses import replace  # noqa: PLC0415

            runs[i] = replace(r, label=f"{r.label} ({n + 1})")
    out = prepare_out_dir(args.out)
    path = write_report(runs, out)
    print(f"report: {path} ({len(runs)} run{'s' if len(runs) > 1 else ''}, "
          f"{path.stat().st_size / 1024:.0f} KiB)", file=sys.stdout)
    return 0
