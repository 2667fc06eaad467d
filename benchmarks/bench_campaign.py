"""Campaign throughput: runs/s on 1 and 2 workers, on the process pool and on Dask,
against the machine's own ceiling.

Builds a campaign of ``--runs`` offline runs (the designed FCS-MPC position config, the
paper's cycle stretched to ``--duration`` s, one seed per run) and runs its cells through
the campaign engine (:func:`hil.campaign.engine.run_tasks` with
:func:`hil.campaign.worker.run_cell`, what ``hil campaign`` does) on a process pool of 1
and 2 workers and on a Dask ``LocalCluster`` of 1 and 2 worker processes. Each executor
first runs one cell per worker untimed (kernels loaded, the cluster up), then the timed
campaign.

The ceiling: the same cells run by 1, then 2 *independent* processes at once (each a
fresh interpreter that warms up, waits for the start and runs every cell itself: no pool,
no pipes, no scheduler). Their speed-up from 1 to 2 is what this machine gives two
CPU-bound processes of this work; the pool's speed-up divided by it says whether the
campaign code or the machine is the limit.

Prints runs/s, the speed-up from 1 to 2 workers (target >= 1.7x) beside the ceiling, and
the Dask overhead per run against the pool on as many workers (target <= 10 % for runs
of >= 0.5 s), with the load average before and after. Exit 1 if a target is missed.

    .venv/bin/python benchmarks/bench_campaign.py                   # 16 runs of 2 s
    .venv/bin/python benchmarks/bench_campaign.py --duration 8      # runs of >= 0.5 s
    .venv/bin/python benchmarks/bench_campaign.py --runs 4 --duration 0.01   # smoke only
    .venv/bin/python benchmarks/bench_campaign.py --profile          # where a cell's time goes

Run it on a quiet machine: the ratios mean nothing while other work shares the cores.
"""

from __future__ import annotations

import argparse
import os
import subprocess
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


def cell_tasks(runs: int, duration: float) -> list[Task]:
    """The benchmark's cells as the engine's tasks."""
    with tempfile.TemporaryDirectory() as tmp:
        campaign = load_campaign(campaign_file(Path(tmp), runs, duration))
        cells = expand(campaign, code_version())
    return [Task(c.id, run_cell, (c.task,)) for c in cells]


def solo(runs: int, duration: float) -> int:
    """One independent process of the ceiling: warm up, say ready, wait for the start
    (a line on stdin), run every cell here, print when it ended and the runs passed."""
    tasks = cell_tasks(runs, duration)
    run_cell(*tasks[0].args)  # kernels and codec loaded, as a warmed pool worker
    print("ready", flush=True)
    sys.stdin.readline()
    passed = sum(run_cell(*task.args)["status"] == "passed" for task in tasks)
    # the instant the last run ended (CLOCK_MONOTONIC, the same clock in every process):
    # the interpreter's exit afterwards is no part of the runs
    print(f"{time.monotonic()!r} {passed}", flush=True)
    return 0


def profile(duration: float) -> int:
    """cProfile of one cell as a warmed pool worker runs it: the calls that take the most."""
    import cProfile
    import pstats

    tasks = cell_tasks(2, duration)
    run_cell(*tasks[0].args)  # kernels and codec loaded, as a warmed pool worker
    profiler = cProfile.Profile()
    profiler.enable()
    row = run_cell(*tasks[1].args)
    profiler.disable()
    print(f"one cell of {duration:g} s simulated: {row['run_wall_s']:.3f} s (under cProfile)")
    pstats.Stats(profiler).sort_stats("cumulative").print_stats(25)
    return 0


def ceiling(processes: int, runs: int, duration: float) -> tuple[float, int]:
    """Wall seconds for ``processes`` independent processes to run the ``runs`` cells each,
    all started together, and the runs that passed."""
    cmd = [sys.executable, __file__, "--solo", "--runs", str(runs), "--duration", repr(duration)]
    children = [subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
                for _ in range(processes)]
    try:
        for child in children:
            assert child.stdout is not None
            if child.stdout.readline().strip() != "ready":
                raise RuntimeError("a ceiling process did not start")
        t0 = time.monotonic()
        for child in children:
            assert child.stdin is not None
            child.stdin.write("go\n")
            child.stdin.flush()
        outputs = [child.communicate(timeout=3600)[0] for child in children]
    finally:
        for child in children:
            if child.poll() is None:
                child.kill()
    ends, passed = zip(*((float(end), int(ok)) for end, ok in map(str.split, outputs)),
                       strict=True)
    return max(ends) - t0, sum(passed)


WARM_ROUNDS = 5
"""Untimed warm-up rounds at most, until every worker has run a cell."""


def timed(seam: Seam, tasks: list[Task], warm: list[Task]) -> tuple[float, int]:
    """Wall seconds of the timed tasks (after the untimed warm-up: cells until every worker
    has run one, its kernels and codec loaded) and the runs that passed."""
    kept = _Kept(seam)
    done: list[Outcome] = []
    try:
        seen: set[str] = set()
        for _round in range(WARM_ROUNDS):
            warmed: list[Outcome] = []
            run_tasks(kept, warm, retries=0, on_done=warmed.append)
            seen |= {str(o.value["worker"]) for o in warmed if o.value is not None}
            if len(seen) >= seam.workers:
                break
        else:
            print(f"warning: only {len(seen)} of {seam.workers} workers ran a warm-up cell")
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
                        help="simulated seconds per run (2 s is ~0.15 s of wall time)")
    parser.add_argument("--no-dask", action="store_true", help="the process pool only")
    parser.add_argument("--profile", action="store_true",
                        help="only cProfile one cell as a warmed pool worker runs it")
    parser.add_argument("--solo", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.solo:
        return solo(args.runs, args.duration)
    if args.profile:
        return profile(args.duration)
    load_before = os.getloadavg()
    tasks = cell_tasks(args.runs, args.duration)
    results: dict[tuple[str, int], float] = {}
    kinds = ["independent", "pool"] if args.no_dask else ["independent", "pool", "dask"]
    for kind in kinds:
        for workers in (1, 2):
            if kind == "independent":
                wall, ok = ceiling(workers, args.runs, args.duration)
                runs = workers * len(tasks)
            else:
                seam: Seam = (PoolSeam(workers) if kind == "pool"
                              else DaskSeam(local_workers=workers))
                wall, ok = timed(seam, tasks, tasks[:workers])
                runs = len(tasks)
            if ok != runs:
                print(f"{kind} x{workers}: only {ok} of {runs} runs passed")
                return 1
            results[kind, workers] = wall / runs  # s per run
            unit = ("process", "processes") if kind == "independent" else ("worker", "workers")
            print(f"{kind:11s} {workers} {unit[workers > 1]:9s}: {runs} runs "
                  f"in {wall:6.2f} s = {runs / wall:6.2f} runs/s "
                  f"({wall / runs * workers:.3f} s per run per {unit[0]})")
    load_after = os.getloadavg()
    failed = False
    speed_ups = {kind: results[kind, 1] / results[kind, 2] for kind in kinds}
    machine = speed_ups["independent"]
    print(f"speed-up 1 -> 2, independent processes (the machine's ceiling): {machine:.2f}x")
    for kind in kinds[1:]:
        speed_up = speed_ups[kind]
        verdict = "ok" if speed_up >= SPEED_UP_MIN else f"below {SPEED_UP_MIN}x"
        failed |= speed_up < SPEED_UP_MIN
        print(f"speed-up 1 -> 2 workers, {kind}: {speed_up:.2f}x ({verdict}); "
              f"{speed_up / machine:.0%} of the ceiling")
    if machine < SPEED_UP_MIN:
        print(f"the machine itself gives independent processes {machine:.2f}x < "
              f"{SPEED_UP_MIN}x: no executor can reach the target here")
    if not args.no_dask:
        for workers in (1, 2):
            overhead = results["dask", workers] / results["pool", workers] - 1.0
            verdict = "ok" if overhead <= DASK_OVERHEAD_MAX else f"above {DASK_OVERHEAD_MAX:.0%}"
            failed |= overhead > DASK_OVERHEAD_MAX
            print(f"Dask overhead per run on {workers} worker{'s' * (workers > 1)}: "
                  f"{overhead:+.1%} ({verdict})")
    per_run = results["pool", 1]
    print(f"{os.cpu_count()} cores; load average {load_before[0]:.2f} before, "
          f"{load_after[0]:.2f} after; {per_run:.3f} s per run on one worker"
          + ("" if per_run >= 0.5 else " (under 0.5 s: the Dask target does not apply)"))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
