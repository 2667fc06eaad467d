"""Memory is flat in the run length: peak RSS of a short and a 10x longer run.

Runs ``hil bench`` in lockstep (the paper config, its cycle followed by standstill) and
``hil simulate`` for a short and a long duration and prints the peak resident set size
of every process (the bench orchestrator, the plant and the firmware node, each as it
reports it in ``timing.json`` ``peak_rss_mib``; offline, the ``hil simulate`` process as
the kernel reports it for a waited child). The nodes stream their records to disk in
chunks and the outputs are assembled block by block, so the long run's peaks stay
within 10 % of the short run's (exit 1 if not). The load average before and after is
printed with the figures (peak RSS does not depend on the load, the wall times do).

    .venv/bin/python benchmarks/bench_memory.py                     # 2 s and 20 s
    .venv/bin/python benchmarks/bench_memory.py --short 0.2 --long 2 --no-bench
    .venv/bin/python benchmarks/bench_memory.py --short 0.05 --long 0.5 --no-simulate

The last is the pair tests/ once ran (2 000 and 20 000 lockstep steps: before the records
were streamed each step cost the bench ~2.7 KiB, 48 MiB over the 18 000 more, beyond the
10 % limit), and ``--short 0.5 --long 5 --no-bench`` the offline one (20 000 and 200 000
steps: the old preallocated record grew tens of MiB over them).

The 20 s lockstep run is 800 000 control steps over the embedded hub: several minutes.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "bench_configs" / "paper_mpc_position_designed.toml"
HIL = [sys.executable, "-m", "hil.cli.main"]
LIMIT = 0.10
"""Largest allowed growth of a peak from the short to the long run."""


def bench_peaks(duration: float, out: Path) -> dict[str, float]:
    cmd = [*HIL, "bench", str(CONFIG), "--mode", "lockstep", "--duration", repr(duration),
           "--out", str(out), "--no-progress"]
    start = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr}")
    peaks: dict[str, float] = json.loads((out / "timing.json").read_text())["peak_rss_mib"]
    steps = json.loads((out / "metrics.json").read_text())["steps"]
    return {**peaks, "steps": steps, "wall_s": wall}


def simulate_peak(duration: float, out: Path) -> dict[str, float]:
    # a fresh interpreter per run, so RUSAGE_CHILDREN holds this run's peak only
    code = ("import resource, subprocess, sys, json; "
            "p = subprocess.run(sys.argv[1:], capture_output=True); "
            "print(json.dumps([p.returncode, "
            "resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0]))")
    cmd = [*HIL, "simulate", str(CONFIG), "--duration", repr(duration), "--out", str(out),
           "--no-progress"]
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", code, *cmd], capture_output=True, text=True,
                          check=True)
    rc, peak = json.loads(done.stdout)
    if rc != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({rc})")
    return {"simulate": peak, "wall_s": time.perf_counter() - start}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--short", type=float, default=2.0, help="short run, s (default 2)")
    parser.add_argument("--long", type=float, default=20.0, help="long run, s (default 20)")
    parser.add_argument("--no-bench", action="store_true", help="offline simulate only")
    parser.add_argument("--no-simulate", action="store_true", help="lockstep bench only")
    args = parser.parse_args()
    failed = False
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        rows: list[tuple[str, dict[str, float], dict[str, float]]] = []
        # a kernel compiled (not loaded from numba's cache) costs ~90 MiB once: a tiny run
        # first, so that neither measured run compiles
        simulate_peak(0.001, Path(tmp) / "warm")
        if not args.no_simulate:
            rows.append(("simulate", simulate_peak(args.short, Path(tmp) / "s1"),
                         simulate_peak(args.long, Path(tmp) / "s2")))
        if not args.no_bench:
            rows.append(("bench", bench_peaks(args.short, Path(tmp) / "b1"),
                         bench_peaks(args.long, Path(tmp) / "b2")))
    load_after = os.getloadavg()
    print(f"peak RSS (MiB), {args.short:g} s vs {args.long:g} s, limit +{LIMIT:.0%}; "
          f"load {' '.join(f'{x:.2f}' for x in load_before)} before, "
          f"{' '.join(f'{x:.2f}' for x in load_after)} after")
    print(f"{'run':10} {'process':10} {'short':>9} {'long':>9} {'growth':>8}")
    for run, short, long in rows:
        for proc in ("simulate", "bench", "plant", "firmware"):
            if proc not in short or short[proc] is None:
                continue
            growth = long[proc] / short[proc] - 1.0
            failed |= growth > LIMIT
            print(f"{run:10} {proc:10} {short[proc]:9.1f} {long[proc]:9.1f} {growth:+8.1%}")
        print(f"{run:10} {'wall s':10} {short['wall_s']:9.1f} {long['wall_s']:9.1f}")
    print("FLAT" if not failed else "NOT FLAT: a peak grew more than the limit")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
