"""Campaign throughput: runs/s on 1 and 2 workers, on the process pool and on Dask.

Builds a campaign of ``--runs`` offline runs (the designed FCS-MPC position config, the
paper's cycle stretched to ``--duration`` s, one seed per run) and runs its cells through
the campaign engine (:func:`hil.campaign.engine.run_tasks` with
:func:`hil.campaign.worker.run_cell`, what ``hil campaign`` does) on a process pool of 1
and 2 workers and on a Dask ``LocalCluster`` of 1 and 2 worker processes. Each executor
first runs one cell per worker untimed (kernels loaded, the cluster up), then the timed
campaign. Prints runs/s, the speed-up from 1 to 2 workers (target >= 1.7x) and the Dask
overhead per run against the pool on as many workers (target <= 10 % for runs of >= 0.5 s),
with the load average before and after. Exit 1 if a target is missed.

    .venv/bin/python benchmarks/bench_campaign.py                      # 16 runs of 2 s
    .venv/bin/python benchmarks/bench_campaign.py --runs 4 --duration 0.01   # smoke only

Run it on a quiet machine: the ratios mean nothing while other work shares the cores.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hil.campaign.cells import expand  # noqa: E402
from hil.campaign.engine import Outcome, Task, run_tasks  # noqa: E402
from hil.campaign.executors import DaskSeam, PoolSeam, Seam  # noqa: E402
from hil.campaign.spec import load_campaign  # noqa: E402
from hil.campaign.worker import run_cell  # noqa: E402
from hil.runtime.manifest import code_version  # noqa: E402

SPEED_UP_MIN = 1.7
DASK_OVERHEAD_MAX = 0.10
CONFIGS = ROOT / "bench_configs"


class _Kept:
    """A seam the engine may not close between the warm-up and the timed campaign."""

    def __init__(self, seam: Seam) -> None:
        self.seam = seam
        self.description = seam.description
        self.workers = seam.workers

    def executor(self) -> Any:
        return self.seam.executor()

    def renew(self) -> None:
        self.seam.renew()

    def is_infrastructure(self, exc: BaseException) -> bool:
        return self.seam.is_infrastructure(exc)

    def close(self, *, interrupted: bool) -> None:
        if interrupted:
            self.seam.close(interrupted=True)


def campaign_file(folder: Path, runs: int, duration: float) -> Path:
    path = folder / "bench.toml"
    seeds = ", ".join(str(i + 1) for i in range(runs))
    path.write_text(f"""
[campaign]
name = "bench"
duration_s = {duration}
keep_traces = false
[axes]
configs = ["{CONFIGS}/paper_mpc_position_designed.toml"]
scenarios = ["{CONFIGS}/scenarios/paper_cycle.toml"]
seeds = [{seeds}]
""", encoding="utf-8")
    return path


def timed(seam: Seam, tasks: list[Task], warm: list[Task]) -> tuple[float, int]:
    """Wall seconds of the timed tasks (after the untimed warm-up) and the runs that passed."""
    kept = _Kept(seam)
    done: list[Outcome] = []
    try:
        run_tasks(kept, warm, retries=0, on_done=lambda o: None)
        t0 = time.perf_counter()
        run_tasks(kept, tasks, retries=0, on_done=done.append)
        wall = time.perf_counter() - t0
    finally:
        seam.close(interrupted=False)
    ok = sum(1 for o in done if o.value is not None and o.value.get("status") == "passed")
    return wall, ok


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=16, help="runs per campaign")
    parser.add_argument("--duration", type=float, default=2.0,
                        help="simulated seconds per run (2 s is ~0.6 s of wall time)")
    parser.add_argument("--no-dask", action="store_true", help="the process pool only")
    args = parser.parse_args()
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        campaign = load_campaign(campaign_file(Path(tmp), args.runs, args.duration))
        cells = expand(campaign, code_version())
    tasks = [Task(c.id, run_cell, (c.task,)) for c in cells]
    results: dict[tuple[str, int], float] = {}
    kinds = ["pool"] if args.no_dask else ["pool", "dask"]
    for kind in kinds:
        for workers in (1, 2):
            seam: Seam = PoolSeam(workers) if kind == "pool" else DaskSeam(local_workers=workers)
            wall, ok = timed(seam, tasks, tasks[:workers])
            if ok != len(tasks):
                print(f"{kind} x{workers}: only {ok} of {len(tasks)} runs passed")
                return 1
            results[kind, workers] = wall
            print(f"{kind:4s} {workers} worker{'s' if workers > 1 else ' '}: {len(tasks)} runs "
                  f"in {wall:6.2f} s = {len(tasks) / wall:6.2f} runs/s "
                  f"({wall / len(tasks) * workers:.3f} s per run per worker)")
    load_after = os.getloadavg()
    failed = False
    for kind in kinds:
        speed_up = results[kind, 1] / results[kind, 2]
        verdict = "ok" if speed_up >= SPEED_UP_MIN else f"below {SPEED_UP_MIN}x"
        failed |= speed_up < SPEED_UP_MIN
        print(f"speed-up 1 -> 2 workers, {kind}: {speed_up:.2f}x ({verdict})")
    if not args.no_dask:
        for workers in (1, 2):
            overhead = results["dask", workers] / results["pool", workers] - 1.0
            verdict = "ok" if overhead <= DASK_OVERHEAD_MAX else f"above {DASK_OVERHEAD_MAX:.0%}"
            failed |= overhead > DASK_OVERHEAD_MAX
            print(f"Dask overhead per run on {workers} worker{'s' * (workers > 1)}: "
                  f"{overhead:+.1%} ({verdict})")
    per_run = results["pool", 1] / len(tasks)
    print(f"{os.cpu_count()} cores; load average {load_before[0]:.2f} before, "
          f"{load_after[0]:.2f} after; {per_run:.3f} s per run on one worker"
          + ("" if per_run >= 0.5 else " (under 0.5 s: the Dask target does not apply)"))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
