"""Campaign throughput: runs/s on 1 and 2 workers, on the process pool and on Dask,
against the machine's own ceiling, repeated until the ratios settle.

Each measurement is what ``hil campaign`` does (:func:`hil.campaign.runner.run_campaign`:
cells expanded, run on the executor, each finished run written to its folder, the tables
and the summary written at the end) for a campaign of offline runs of the designed
FCS-MPC position config on the paper's cycle stretched to ``--duration`` s, one seed per
run, ``keep_traces = false``. Each executor first runs one cell per worker untimed
(kernels and codec loaded, a Dask cluster up), then the timed campaign into a fresh folder.

Sizes: one run is timed in this process first; a 1-worker measurement gets enough runs to
last ``--seconds`` (default 20 s), a 2-worker one twice as many, so every measurement lasts
about as long and the 2-worker ones last >= 20 s at any speed-up below 2.

The ceiling: the same cells run by 1, then 2 *independent* processes started together
(each a fresh interpreter that warms up, waits for the start and runs its cells itself: no
pool, no pipes, no scheduler). Their speed-up is what this machine gives two CPU-bound
processes of this work; an executor's speed-up divided by it says whether the campaign
code or the machine is the limit.

``--repeats`` rounds (default 3), the executors alternated within each (pool then Dask
on 1 worker, pool then Dask on 2; the next round Dask first: ABAB, BABA), so a drift of the
machine hits both. Each measurement also prints the CPU time per run (not wall time: what
the other processes on the machine disturb least) of the campaign's own process (the engine,
the result files, a ``LocalCluster``'s scheduler) and of the workers (or the independent
processes), beside the run's own CPU time measured in one process first: what the executor
costs beyond the runs, and whether two runs at once cost more CPU each than one.

Prints, per ratio, min / median / max over the rounds and the verdict per target on the
median: speed-up from 1 to 2 workers >= 1.7x for the pool and for Dask; Dask overhead per
run against the pool on as many workers <= 10 % (a target for runs of >= 0.5 s only).
Waits first for the quiet-machine check (:func:`hil.timing.quiet.require_quiet`: exit 3,
``machine busy: rerun``, when it stays busy) and prints the load before and after.
Exit 1 if a target is missed.

    .venv/bin/python benchmarks/bench_campaign.py                # the figures (~8 min)
    .venv/bin/python benchmarks/bench_campaign.py --quick        # smoke run, no figures (~1 min)
    .venv/bin/python benchmarks/bench_campaign.py --profile      # where one cell's time goes
    .venv/bin/python benchmarks/bench_campaign.py --parent-costs # the campaign process's parts
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hil.campaign.cells import expand  # noqa: E402
from hil.campaign.engine import Outcome, Task, run_tasks  # noqa: E402
from hil.campaign.executors import DaskSeam, PoolSeam, Seam  # noqa: E402
from hil.campaign.runner import run_campaign  # noqa: E402
from hil.campaign.spec import load_campaign  # noqa: E402
from hil.campaign.worker import run_cell  # noqa: E402
from hil.errors import ConfigError  # noqa: E402
from hil.runtime.manifest import code_version  # noqa: E402
from hil.timing.quiet import load_average, require_quiet  # noqa: E402

SPEED_UP_MIN = 1.7
DASK_OVERHEAD_MAX = 0.10
DASK_TARGET_RUN_S = 0.5
"""The Dask overhead target holds for runs of at least this long (one worker)."""
CONFIGS = ROOT / "bench_configs"
WARM_ROUNDS = 5
"""Untimed warm-up rounds at most, until every worker has run a cell."""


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


def campaign_file(folder: Path, runs: int, duration: float, name: str = "bench.toml") -> Path:
    """A campaign of ``runs`` cells (seeds 1..runs)."""
    path = folder / name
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


def cpu_self() -> float:
    """CPU seconds of this process, every thread."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def cpu_descendants() -> float | None:
    """CPU seconds of every live descendant process (pool workers; Dask nannies and
    workers); None without psutil (it comes with the cluster extra)."""
    try:
        import psutil  # type: ignore[import-untyped]
    except ImportError:
        return None
    total = 0.0
    for child in psutil.Process().children(recursive=True):
        try:
            times = child.cpu_times()
        except psutil.Error:
            continue
        total += times.user + times.system
    return total


def solo(runs: int, duration: float) -> int:
    """One independent process of the ceiling: warm up, say ready, wait for the start
    (a line on stdin), run every cell here, print when it ended and the runs passed."""
    tasks = cell_tasks(runs, duration)
    run_cell(*tasks[0].args)  # kernels and codec loaded, as a warmed pool worker
    print("ready", flush=True)
    sys.stdin.readline()
    cpu0 = cpu_self()
    passed = sum(run_cell(*task.args)["status"] == "passed" for task in tasks)
    # the instant the last run ended (CLOCK_MONOTONIC, the same clock in every process):
    # the interpreter's exit afterwards is no part of the runs; and the runs' CPU time
    print(f"{time.monotonic()!r} {passed} {cpu_self() - cpu0!r}", flush=True)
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


def parent_costs(duration: float, runs: int = 32) -> int:
    """The campaign process's CPU per part, each measured alone (``--parent-costs``)."""
    from hil.campaign.runner import CampaignResult
    from hil.campaign.store import save_run, table_rows, write_tables
    from hil.cli.campaign import _Bar

    with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
        path = campaign_file(Path(tmp), runs, duration)
        cpu0 = cpu_self()
        cells = expand(load_campaign(path), code_version())
        print(f"cells expanded: {(cpu_self() - cpu0) / runs * 1e3:.2f} ms of CPU per cell")
        row = run_cell(cells[0].task)
        out = Path(tmp) / "out"
        out.mkdir()
        rows = {}
        cpu0, wall0 = cpu_self(), time.perf_counter()
        for cell in cells:
            rows[cell.id] = save_run(out, cell, dict(row))
        print(f"a run's files (save_run): {(cpu_self() - cpu0) / runs * 1e3:.2f} ms of CPU, "
              f"{(time.perf_counter() - wall0) / runs * 1e3:.2f} ms wall per run")
        cpu0 = cpu_self()
        write_tables(out, table_rows(cells, rows), name="bench")
        print(f"tables at the end: {(cpu_self() - cpu0) * 1e3:.1f} ms of CPU for {runs} rows")
        bar = _Bar(True)
        bar.start(CampaignResult(cells=cells, selected=cells, rows={}, ran=runs,
                                 executor="no executor (the bar alone)"))
        cpu0 = cpu_self()
        for i in range(50):  # the engine's reports: once a second, and each run's end
            bar.update(i % runs, 0, runs)
            time.sleep(0.1)
        bar.stop()
        print(f"progress bar, reported 10 times a second: {(cpu_self() - cpu0) / 5 * 1e3:.1f} "
              "ms of CPU per second")
    try:
        seam = DaskSeam(local_workers=2)
    except ConfigError as exc:  # distributed missing: the pool's parts only
        print(f"no Dask LocalCluster: {exc}")
        return 0
    try:
        time.sleep(3)  # the cluster settled
        cpu0, kids0 = cpu_self(), cpu_descendants() or 0.0
        time.sleep(10)
        idle, kids = cpu_self() - cpu0, (cpu_descendants() or 0.0) - kids0
        print(f"idle 2-worker LocalCluster: {idle / 10:.1%} of one core in this process, "
              f"{kids / 10:.1%} in its nannies and workers")
    finally:
        seam.close(interrupted=False)
    return 0


@dataclass(frozen=True, slots=True)
class Measured:
    """One measurement."""

    runs: int
    wall_s: float
    parent_cpu_s: float
    workers_cpu_s: float | None

    @property
    def s_per_run(self) -> float:
        return self.wall_s / self.runs


def ceiling(processes: int, runs: int, duration: float) -> Measured:
    """``processes`` independent processes, started together, each running ``runs`` cells."""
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
    ends, passed, cpus = zip(*((float(end), int(ok), float(cpu))
                               for end, ok, cpu in map(str.split, outputs)), strict=True)
    if sum(passed) != processes * runs:
        raise RuntimeError(f"ceiling x{processes}: only {sum(passed)} of "
                           f"{processes * runs} runs passed")
    return Measured(processes * runs, max(ends) - t0, 0.0, sum(cpus))


def timed(seam: Seam, campaign: Path, warm: list[Task]) -> Measured:
    """The timed campaign (``run_campaign`` into a fresh folder, as ``hil campaign`` runs
    it) after the untimed warm-up: cells until every worker has run one."""
    kept = _Kept(seam)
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
        with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
            workers0, parent0 = cpu_descendants(), cpu_self()
            t0 = time.perf_counter()
            result = run_campaign(campaign, Path(tmp) / "out", make_seam=lambda: kept)
            wall = time.perf_counter() - t0
            parent, workers1 = cpu_self() - parent0, cpu_descendants()
    finally:
        seam.close(interrupted=False)
    passed = sum(1 for row in result.rows.values() if row.get("status") == "passed")
    if passed != len(result.selected):
        raise RuntimeError(f"{seam.description}: only {passed} of {len(result.selected)} "
                           "runs passed")
    spent = None if workers0 is None or workers1 is None else workers1 - workers0
    return Measured(len(result.selected), wall, parent, spent)


def own_run_cpu(tasks: list[Task], n: int = 3) -> float:
    """CPU seconds of one warm run in this process (the run alone, no executor): the
    median of ``n``."""
    run_cell(*tasks[0].args)
    costs = []
    for task in tasks[1:n + 1]:
        cpu0 = cpu_self()
        run_cell(*task.args)
        costs.append(cpu_self() - cpu0)
    return statistics.median(costs)


def summary(name: str, values: list[float], fmt: str) -> str:
    """``min / median / max`` of a ratio over the rounds."""
    return (f"{name}: min {format(min(values), fmt)} / median "
            f"{format(statistics.median(values), fmt)} / max {format(max(values), fmt)}")


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], epilog="\n".join(__doc__.splitlines()[-5:]),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=8.0,
                        help="simulated seconds per run (8 s is ~0.6 s of CPU on this "
                        "2-vCPU machine, over the Dask target's 0.5 s; default %(default)s)")
    parser.add_argument("--seconds", type=float, default=20.0,
                        help="how long each measurement should last (default %(default)s s)")
    parser.add_argument("--runs", type=int, default=None,
                        help="runs of a 1-worker measurement (2 workers get twice as many; "
                        "default: enough for --seconds)")
    parser.add_argument("--repeats", type=int, default=3, help="rounds (default %(default)s)")
    parser.add_argument("--no-dask", action="store_true", help="the process pool only")
    parser.add_argument("--no-ceiling", action="store_true",
                        help="skip the independent processes")
    parser.add_argument("--no-quiet", action="store_true",
                        help="skip the quiet-machine wait (the figures are then no results)")
    parser.add_argument("--quick", action="store_true",
                        help="smoke run: --duration 0.05 --runs 2 --repeats 1 --no-quiet")
    parser.add_argument("--profile", action="store_true",
                        help="only cProfile one cell as a warmed pool worker runs it")
    parser.add_argument("--parent-costs", action="store_true",
                        help="only the campaign process's CPU per part (files, bar, tables, "
                        "an idle LocalCluster)")
    parser.add_argument("--solo", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.quick:
        args.duration, args.runs, args.repeats, args.no_quiet = 0.05, 2, 1, True
    if not args.duration > 0 or not args.seconds > 0 or args.repeats < 1 or (
            args.runs is not None and args.runs < 1):
        parser.error("--duration and --seconds must be > 0, --repeats and --runs >= 1")
    if args.solo:
        return solo(args.runs or 1, args.duration)
    if args.profile:
        return profile(args.duration)
    if args.parent_costs:
        return parent_costs(args.duration)
    if args.no_quiet:
        print(f"before: {load_average()} (no quiet-machine check: a smoke run, the figures "
              "are no results)")
    else:
        require_quiet()  # prints the load before, and after when the process ends

    started = time.monotonic()
    probe = cell_tasks(4, args.duration)
    run_cpu = own_run_cpu(probe)
    runs1 = args.runs or max(2, math.ceil(args.seconds / run_cpu))
    runs2 = 2 * runs1
    kinds = ["pool"] if args.no_dask else ["pool", "dask"]
    per_round = (len(kinds) + (not args.no_ceiling)) * 2 * runs1 * run_cpu
    print(f"one run: {run_cpu:.3f} s of CPU in this process; {runs1} runs on 1 worker, "
          f"{runs2} on 2; {args.repeats} rounds of about {per_round:.0f} s each "
          f"(~{args.repeats * (per_round + 10 * (len(kinds) + 1)) / 60:.1f} min in all with "
          "the start of each process and cluster)", flush=True)

    folder = Path(tempfile.mkdtemp(prefix="bench-campaign-files-"))
    files = {1: campaign_file(folder, runs1, args.duration, "one.toml"),
             2: campaign_file(folder, runs2, args.duration, "two.toml")}
    warm = cell_tasks(2, args.duration)
    results: list[dict[tuple[str, int], Measured]] = []
    for round_no in range(args.repeats):
        order = kinds if round_no % 2 == 0 else kinds[::-1]
        got: dict[tuple[str, int], Measured] = {}
        print(f"round {round_no + 1} of {args.repeats} ({' then '.join(order)}; "
              f"{load_average()})", flush=True)
        for workers in (1, 2):
            if not args.no_ceiling:
                got["independent", workers] = ceiling(workers, runs1, args.duration)
            for kind in order:
                seam: Seam = (PoolSeam(workers) if kind == "pool"
                              else DaskSeam(local_workers=workers))
                got[kind, workers] = timed(seam, files[workers], warm[:workers])
            for kind in ["independent", *order] if not args.no_ceiling else order:
                m = got[kind, workers]
                unit = "process" if kind == "independent" else "worker"
                cpu = "; CPU per run: " + (
                    "" if kind == "independent" else
                    f"campaign process {m.parent_cpu_s / m.runs * 1e3:5.1f} ms, ") + (
                    "" if m.workers_cpu_s is None else
                    f"{'processes' if unit == 'process' else 'workers'} "
                    f"{m.workers_cpu_s / m.runs * 1e3:5.0f}"
                    f" ms ({(m.workers_cpu_s / m.runs - run_cpu) * 1e3:+.0f} ms)")
                print(f"  {kind:11s} {workers} {unit}{'es' * (workers > 1 and unit == 'process')}"
                      f"{'s' * (workers > 1 and unit == 'worker')}: {m.runs} runs in "
                      f"{m.wall_s:6.2f} s = {m.runs / m.wall_s:5.2f} runs/s{cpu}", flush=True)
        results.append(got)

    shown = ([] if args.no_ceiling else ["independent"]) + kinds
    speed_ups = {k: [r[k, 1].s_per_run / r[k, 2].s_per_run for r in results] for k in shown}
    print(f"\nover {args.repeats} round{'s' * (args.repeats > 1)} ({runs1} runs on 1 worker, "
          f"{runs2} on 2; one run {run_cpu:.3f} s of CPU):")
    for kind in shown:
        label = ("independent processes (the machine's ceiling)" if kind == "independent"
                 else kind)
        extra = ""
        if kind != "independent" and not args.no_ceiling:
            share = [a / b for a, b in zip(speed_ups[kind], speed_ups["independent"],
                                           strict=True)]
            extra = f" ({statistics.median(share):.0%} of the ceiling, median)"
        print("  " + summary(f"speed-up 1 -> 2, {label}", speed_ups[kind], ".2f") + "x"
              + extra)
    overheads: dict[int, list[float]] = {}
    if not args.no_dask:
        for w in (1, 2):
            overheads[w] = [r["dask", w].s_per_run / r["pool", w].s_per_run - 1.0
                            for r in results]
            print("  " + summary(f"Dask overhead per run, {w} worker{'s' * (w > 1)}",
                                 overheads[w], "+.1%"))
    per_run = statistics.median(r["pool", 1].s_per_run for r in results)
    failed = False
    print("verdicts (on the medians" + ("; a smoke run: they decide nothing" if args.no_quiet
                                       else "") + "):")
    for kind in kinds:
        median = statistics.median(speed_ups[kind])
        hits = sum(s >= SPEED_UP_MIN for s in speed_ups[kind])
        ok = median >= SPEED_UP_MIN
        failed |= not ok
        print(f"  speed-up >= {SPEED_UP_MIN}x, {kind}: {'met' if ok else 'NOT met'} "
              f"({median:.2f}x; {hits} of {args.repeats} rounds)")
    for w, values in overheads.items():
        median = statistics.median(values)
        hits = sum(v <= DASK_OVERHEAD_MAX for v in values)
        if per_run < DASK_TARGET_RUN_S:
            print(f"  Dask overhead <= {DASK_OVERHEAD_MAX:.0%}, {w} worker{'s' * (w > 1)}: "
                  f"does not apply ({per_run:.3f} s per run < {DASK_TARGET_RUN_S} s; "
                  f"{median:+.1%})")
            continue
        ok = median <= DASK_OVERHEAD_MAX
        failed |= not ok
        print(f"  Dask overhead <= {DASK_OVERHEAD_MAX:.0%}, {w} worker{'s' * (w > 1)}: "
              f"{'met' if ok else 'NOT met'} ({median:+.1%}; {hits} of {args.repeats} rounds)")
    if not args.no_ceiling:
        machine = statistics.median(speed_ups["independent"])
        if machine < SPEED_UP_MIN:
            print(f"  the machine itself gives independent processes {machine:.2f}x < "
                  f"{SPEED_UP_MIN}x: no executor can reach the target here")
    print(f"{os.cpu_count()} cores; {per_run:.3f} s per run on one pool worker (median); "
          f"the benchmark took {(time.monotonic() - started) / 60:.1f} min")
    if args.no_quiet:
        print(f"after: {load_average()}")
        return 0  # a smoke run: it ran; its figures decide nothing
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
