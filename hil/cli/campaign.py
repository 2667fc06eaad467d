"""``hil campaign``: configs x scenarios x fault schedules x seeds, judged, on all cores or
on a Dask cluster, resumable (see :mod:`hil.campaign`)."""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from typing import TYPE_CHECKING

from rich.progress import (
    BarColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from hil.campaign.summary import headline
from hil.cli.common import stderr_console

if TYPE_CHECKING:
    from hil.campaign.executors import Seam
    from hil.campaign.runner import CampaignResult

EPILOG = """\
examples:
  hil campaign bench_configs/campaigns/smoke.toml --out runs/smoke
  hil campaign bench_configs/campaigns/smoke.toml --out runs/smoke --workers 2
  hil campaign bench_configs/campaigns/paper.toml --out runs/paper --dask-local 2
  hil campaign bench_configs/campaigns/paper.toml --out runs/paper \\
      --scheduler tcp://10.0.0.5:8786
  hil campaign bench_configs/campaigns/smoke.toml --out runs/smoke --only 3f2a9c01d4e7
  hil report runs/smoke                       # the summary as runs/smoke/index.html

writes OUT/results.csv and OUT/results.jsonl (one row per run: cell, the axes, passed,
status, message, worker, the metrics.json keys with nested ones joined by dots),
OUT/junit.xml (one test case per run), OUT/summary.md (pass matrix, worst cases, how to
reproduce a run) and OUT/runs/<cell>/ (row.json, metrics.json, trace.npz, drive.json).
Rerunning the same command resumes: finished runs are kept, runs lost to the
infrastructure are run again, Ctrl-C keeps every finished run (exit 130).
Exit 0 every run passed, 1 a run failed its criteria, 2 a bad campaign file or option
(or distributed missing for a Dask option), 3 a scheduler unreachable or runs lost.
"""


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil campaign``."""
    parser = subparsers.add_parser(
        "campaign", help="a test campaign: configs x scenarios x faults x seeds, judged",
        description="Run every cell of CAMPAIGN (the Cartesian product of its axes) offline "
        "or in lockstep, judge each by the campaign's criteria (the pytest plugin's checks) "
        "on a local process pool or a Dask cluster, and tabulate the results.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("campaign", metavar="CAMPAIGN",
                        help="campaign TOML (see bench_configs/campaigns/)")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="output directory (created if needed; a rerun resumes)")
    parser.add_argument("--only", action="append", default=[], metavar="CELL",
                        help="rerun just this cell (its id from results.csv; repeatable)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="local process pool of N workers (default: all cores)")
    where.add_argument("--dask-local", type=int, default=None, metavar="N",
                       help="start a Dask LocalCluster of N worker processes")
    where.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                       help="run on the Dask cluster of this scheduler")
    parser.add_argument("--retries", type=int, default=None, metavar="N",
                        help="resubmit runs lost to the infrastructure up to N times "
                        "(default: [campaign] retries, 1)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


REFRESH_S = 0.5
"""The bar is redrawn at most this often, and only when the engine reports (each run's
end, or once a second): rich's own refresh thread redraws 10 times a second, about
7 ms of the parent's CPU a second, taken from the workers sharing the cores."""


class _Bar:
    """runs done / failed / ETA with rich."""

    def __init__(self, enabled: bool) -> None:
        self.progress: Progress | None = None
        self.enabled = enabled
        self.task = TaskID(0)
        self._drawn = 0.0

    def start(self, result: CampaignResult) -> None:
        print(f"campaign: {len(result.selected)} runs ({result.skipped} already finished, "
              f"{result.ran} to run) on {result.executor}", file=sys.stderr)
        if not self.enabled or not result.ran:
            return
        self.progress = Progress(
            TextColumn("[bold]campaign"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
            TextColumn("[red]{task.fields[failed]} failed"), TimeElapsedColumn(),
            TextColumn("ETA"), TimeRemainingColumn(), console=stderr_console(), transient=True,
            auto_refresh=False)
        self.task = self.progress.add_task("campaign", total=result.ran, failed=0)
        self.progress.start()

    def update(self, done: int, failed: int, total: int) -> None:
        if self.progress is not None:
            self.progress.update(self.task, completed=done, total=total, failed=failed)
            now = time.monotonic()
            if now - self._drawn >= REFRESH_S:  # the last state is drawn on stop()
                self.progress.refresh()
                self._drawn = now

    def stop(self) -> None:
        if self.progress is not None:
            self.progress.stop()
            self.progress = None


def run(args: argparse.Namespace) -> int:
    """Execute ``hil campaign``."""
    from hil.campaign.executors import make_seam  # noqa: PLC0415
    from hil.campaign.runner import run_campaign  # noqa: PLC0415
    from hil.errors import ConfigError  # noqa: PLC0415

    if args.retries is not None and not 0 <= args.retries <= 10:
        raise ConfigError(f"--retries must be 0..10, got {args.retries}")

    def seam() -> Seam:
        return make_seam(workers=args.workers, dask_local=args.dask_local,
                         scheduler=args.scheduler)

    if args.dask_local is not None or args.scheduler is not None:
        from hil.campaign.executors import _distributed  # noqa: PLC0415

        _distributed("--dask-local" if args.dask_local is not None else "--scheduler")
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    if args.dask_local is not None and args.dask_local < 1:
        raise ConfigError(f"--dask-local must be >= 1, got {args.dask_local}")
    bar = _Bar(not args.no_progress)
    command = shlex.join(["hil", "campaign", args.campaign, "--out", args.out,
                          *(f"--only={c}" for c in args.only)])
    try:
        result = run_campaign(args.campaign, args.out, make_seam=seam, only=args.only,
                              retries=args.retries, progress=bar.update, command=command,
                              on_start=bar.start)
    finally:
        bar.stop()
    statuses: dict[str, int] = {}
    for cell in result.selected:
        status = str(result.rows.get(cell.id, {}).get("status", "not run"))
        statuses[status] = statuses.get(status, 0) + 1
    print(f"campaign: {len(result.selected)} runs: "
          + ", ".join(f"{n} {s}" for s, n in sorted(statuses.items()))
          + f"; wrote {args.out}/results.csv, results.jsonl, junit.xml, summary.md")
    for cell in result.selected:
        row = result.rows.get(cell.id, {})
        if row and not row.get("passed"):
            print(f"  {cell.id} {row.get('status')}: {headline(str(row.get('message')))}")
    return result.exit_code
