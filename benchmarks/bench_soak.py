"""Soak: 10 minutes of real time at the shipped time scale on the embedded hub with a fault
schedule running. Passes when the receivers counted nothing the schedule did not inject
(zero unexplained lost/duplicate/out-of-order/corrupt frames), no unexplained deadline
miss, and the resident memory of every process (bench, plant, firmware, hub) at the end
is at most 10 % above what it was after 30 s. A warm-up run of the same command
(``WARM_CYCLES``) fills numba's cache first, so no node compiles inside the soak.

A deadline miss is explained when the machine took the time: the bench runs with
``--watch-host`` (a watcher per CPU at the top SCHED_FIFO priority, which preempts every
process of the bench, records when it could not run) and ``timing.json`` ``host_stalls``
counts a miss as the host's when the stalls left its answer window less than a median
round trip (:func:`hil.timing.stalls.explain_misses`). Without the privilege for
SCHED_FIFO nothing is explained.

    .venv/bin/python benchmarks/bench_soak.py                        # 10 min, soak.toml
    .venv/bin/python benchmarks/bench_soak.py --minutes 2 --out runs/soak
    .venv/bin/python benchmarks/bench_soak.py --no-quiet-check --minutes 0.6   # smoke

Prints one line per process (RSS after 30 s, at the end, growth) and the frame accounting;
exit 0 when every check passes, 1 otherwise. Wall-clock figures depend on the machine's load.

A real-time figure is taken on a quiet machine only: the benchmark first waits (at most 5
minutes) for :func:`hil.timing.quiet.require_quiet` (every CPU >= 90 % idle over 5 s, no
host stall over 2 ms where SCHED_FIFO is permitted) and otherwise prints ``machine busy:
rerun`` and exits 3. ``--no-quiet-check`` skips it (a smoke on a busy machine): the output
is then marked ``NOT A QUIET-MACHINE FIGURE``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "bench_configs" / "paper_mpc_realtime.toml"
FAULTS = ROOT / "bench_configs" / "faults" / "soak.toml"
WARM_CYCLES = 1000
"""Cycles of the warm-up run (10 s at the shipped 10 ms): every fault kind of the schedule
fires in it (the sparsest, ``stale_counter``, every 700th command)."""
HIL = [sys.executable, "-m", "hil.cli.main"]
FIRST_SAMPLE_S = 30.0
SAMPLE_EVERY_S = 5.0
MAX_GROWTH = 0.10
NOT_QUIET = "NOT A QUIET-MACHINE FIGURE"


def _children(pid: int) -> list[int]:
    out: list[int] = []
    try:
        tasks = Path(f"/proc/{pid}/task").iterdir()
        for task in tasks:
            text = (task / "children").read_text()
            out.extend(int(c) for c in text.split())
    except OSError:
        pass
    return out


def _tree(pid: int) -> list[int]:
    pids, todo = [], [pid]
    while todo:
        p = todo.pop()
        pids.append(p)
        todo.extend(_children(p))
    return pids


def _rss_kib(pid: int) -> tuple[str, int] | None:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    rss = next((int(line.split()[1]) for line in status.splitlines()
                if line.startswith("VmRSS:")), None)
    if rss is None:
        return None
    args = [a.decode(errors="replace") for a in cmdline if a]
    name = "watcher" if "hil.timing.stalls" in args else "bench"
    for role in ("plant", "firmware", "can_remote", "hub"):
        if role in args or any(role in a for a in args[1:3]):
            name = "hub" if role in ("can_remote", "hub") else role
            break
    return name, rss


def _sample(pid: int) -> dict[str, int]:
    out: dict[str, int] = {}
    for p in _tree(pid):
        got = _rss_kib(p)
        if got is not None:
            name, rss = got
            key = name if name not in out else f"{name}:{p}"
            out[key] = rss
    return out


PAUSE_WINDOW_S = 0.05


def _after_whole_machine_pauses(out: Path, ticks: list[int]) -> tuple[float, float]:
    """The share of ``ticks`` (and of all ticks) that came within :data:`PAUSE_WINDOW_S`
    after a stall every watched CPU had at once."""
    import numpy as np

    from hil.timing.stalls import read_stalls

    per_cpu = [[(st.due_s, st.woke_s) for st in read_stalls(path)]
               for path in sorted((out / "host_stalls").glob("stalls-*.txt"))]
    if not per_cpu:
        return 0.0, 0.0
    common = per_cpu[0]
    for other in per_cpu[1:]:
        common = [(max(a, c), min(b, d)) for a, b in common for c, d in other
                  if c < b and d > a]
    tick_s = np.fromfile(out / "nodes" / "plant_tick.f64", dtype=np.float64)
    if not common or tick_s.size == 0:
        return 0.0, 0.0
    ends = np.sort(np.array([b for _, b in common]))

    def after_pause(times: np.ndarray) -> np.ndarray:
        i = np.searchsorted(ends, times)  # the last pause ending before each time
        last = ends[np.maximum(i - 1, 0)]
        return (i > 0) & (times - last <= PAUSE_WINDOW_S)

    chosen = tick_s[[k for k in ticks if 0 <= k < tick_s.size]]
    return float(after_pause(chosen).mean()), float(after_pause(tick_s).mean())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--config", type=Path, default=CONFIG)
    parser.add_argument("--faults", type=Path, default=FAULTS)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--rt-priority", type=int, default=None, metavar="N",
                        help="run the node loops at SCHED_FIFO priority N (hil bench "
                             "--rt-priority; 0: normal scheduling; default: the config's "
                             "[timing] rt_priority, 80 in the shipped one, where permitted)")
    parser.add_argument("--no-quiet-check", action="store_true",
                        help=f"skip the quiet-machine gate (output marked {NOT_QUIET!r})")
    args = parser.parse_args()
    if not args.minutes > 0:
        parser.error("--minutes must be > 0")
    if args.rt_priority is not None and not 0 <= args.rt_priority <= 99:
        parser.error("--rt-priority must be 0..99")
    from hil.config import BenchConfig
    from hil.timing.quiet import load_average, require_quiet

    if args.no_quiet_check:
        print(f"quiet-machine check skipped (--no-quiet-check): {NOT_QUIET}\n"
              f"before: {load_average()}")
    else:
        require_quiet()

    config = BenchConfig.from_toml(args.config)
    scale = config.timing.time_scale
    period = config.control_period
    duration = args.minutes * 60.0 / scale
    out = args.out or Path(tempfile.mkdtemp(prefix="soak-"))

    def bench(seconds: float, folder: Path) -> list[str]:
        return [*HIL, "bench", str(args.config), "--mode", "realtime", "--duration",
                repr(seconds), "--faults", str(args.faults), "--out", str(folder),
                "--no-progress", "--no-plots", "--watch-host",
                *(["--rt-priority", str(args.rt_priority)]
                  if args.rt_priority is not None else [])]

    cmd = bench(duration, out)
    # Warm-up: a short run of the same command fills numba's cache first. A node that
    # compiles its kernels inside the soak grows by what LLVM keeps (a cold cache showed
    # the plant at 236 MiB after 30 s and 302 MiB at the end, against ~162 MiB warm:
    # kernels first used late in the run compile then), which says nothing of a leak.
    warm = bench(WARM_CYCLES * period, Path(tempfile.mkdtemp(prefix="soak-warm-")) / "r")
    t_warm = time.monotonic()
    warmed = subprocess.run(warm, capture_output=True, text=True, check=False)
    if warmed.returncode not in (0, 1):  # 1: a short run's timing checks, not a failure here
        print(f"warm-up run failed (exit {warmed.returncode}): {warmed.stderr.strip()[-400:]}")
        return 3
    print(f"warm-up: {WARM_CYCLES} cycles of the same command first (kernels compiled and "
          f"cached), {time.monotonic() - t_warm:.0f} s", flush=True)
    print(f"soak: {args.minutes:g} min real time at time_scale {scale:g} "
          f"({duration:.3f} s simulated, {round(duration / period)} cycles), faults "
          f"{args.faults.name}, out {out}", flush=True)
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    first: dict[str, int] | None = None
    last: dict[str, int] = {}
    while proc.poll() is None:
        time.sleep(1.0)
        elapsed = time.monotonic() - t0
        if first is None and elapsed >= FIRST_SAMPLE_S:
            first = _sample(proc.pid)
            print(f"  t = {elapsed:.0f} s: RSS {first} KiB", flush=True)
        elif first is not None and int(elapsed) % int(SAMPLE_EVERY_S) == 0:
            sample = _sample(proc.pid)
            if len(sample) >= len(first) - 1:  # at the end the nodes exit one by one
                last = sample
    err = proc.stderr.read() if proc.stderr else ""
    wall = time.monotonic() - t0
    print(f"  bench exited {proc.returncode} after {wall:.0f} s")
    ok = proc.returncode in (0, 1)  # 1: a timing check failed (the misses are judged below)
    if proc.returncode != 0:
        print("  " + "\n  ".join(err.strip().splitlines()[-5:]))
    if first is None:
        print("  run ended before the first RSS sample")
        return 1
    print(f"  end: RSS {last} KiB")
    for name, rss0 in first.items():
        rss1 = last.get(name)
        if rss1 is None:
            print(f"  {name:10s} {rss0 / 1024:7.1f} MiB -> (gone before the last sample)")
            continue
        growth = (rss1 - rss0) / rss0
        verdict = "ok" if growth <= MAX_GROWTH else "FAIL"
        ok = ok and growth <= MAX_GROWTH
        print(f"  {name:10s} {rss0 / 1024:7.1f} MiB -> {rss1 / 1024:7.1f} MiB "
              f"({growth:+.1%}) {verdict}")
    timing_path = out / "timing.json"
    if not timing_path.exists():
        print("  no timing.json")
        return 1
    timing = json.loads(timing_path.read_text())
    print(f"  ended by {timing['ended_by']}; the bench's own timing checks: "
          + ("PASS" if timing["passed"] else "FAIL (" + "; ".join(timing["violations"]) + ")"))
    ok = ok and timing["ended_by"] == "completed"
    unexplained = timing.get("unexplained", {})
    misses = timing["deadline_misses"]
    print(f"  cycles {timing['cycles']}, deadline misses {misses}, latency p50/p99/max "
          f"{timing['latency_us']['p50']:.0f}/{timing['latency_us']['p99']:.0f}/"
          f"{timing['latency_us']['max']:.0f} µs")
    print(f"  frames injected {timing.get('injected')}, unexplained {unexplained}")
    host = timing["host_stalls"]
    print(f"  host stalls (watchers on CPUs {host['cpus']}): "
          + (f"{host['stalls']}, {host['stolen_s']:.2f} s stolen in all, longest "
             f"{host['longest_ms']:.1f} ms" if host["watched"]
             else "not watched (no SCHED_FIFO)"))
    unexplained_misses = host["deadline_misses_unexplained"]
    if unexplained_misses is None:
        unexplained_misses = misses - int(timing.get("deadline_misses_by_faults") or 0)
    print(f"  deadline misses: {timing.get('deadline_misses_by_faults', 0)} caused by the "
          f"schedule, {host['deadline_misses_by_host'] or 0} by host stalls (less than a "
          f"median round trip left of the window, a stall's aftermath included), "
          f"{unexplained_misses} unexplained"
          + (f" (first ticks {host['unexplained_miss_ticks'][:10]})"
             if host["unexplained_miss_ticks"] else ""))
    if host["watched"] and host["unexplained_miss_ticks"]:
        near, base = _after_whole_machine_pauses(out, host["unexplained_miss_ticks"])
        print(f"  of the first {len(host['unexplained_miss_ticks'])} unexplained misses "
              f"{near:.0%} came within {PAUSE_WINDOW_S * 1e3:.0f} ms after a stall of every "
              f"CPU at once (the whole VM paused), against {base:.0%} of all ticks")
    ok = ok and unexplained_misses == 0 and not any(unexplained.values())
    print("soak: " + ("PASS" if ok else "FAIL")
          + (f" ({NOT_QUIET}; after: {load_average()})" if args.no_quiet_check else ""))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
