"""Each real-time optimisation on and off, in alternating runs: what it changes.

For every optimisation the bench offers as a switch, short real-time runs of the shipped
paper cycle (``bench_configs/paper_mpc_realtime.toml``, ``--duration`` simulated s) on the
embedded hub, on and off in turn (on, off, off, on, ...), so both see the same machine:

==================  ===========================================================
optimisation        on / off
==================  ===========================================================
``rt_priority``     ``--rt-priority 80`` (SCHED_FIFO node loops) / normal scheduling
``adaptive_spin``   ``[timing] adaptive_spin = true`` (the spin margin follows the
                    oversleep, 20-300 µs) / a fixed 300 µs spin
``statistics``      ``[timing] statistics = false`` (no per-cycle timing samples) /
                    ``true`` (the shipped default: the cost of the measurement itself)
==================  ===========================================================

Per variant it prints the medians over its runs of the command latency p50 and p99, the
tick error p99 (``period_error_us``), the deadline misses and the plant loop's CPU per
cycle, then the ratio on/off of each. None of these changes a lockstep result (lockstep
runs do not pace; ``tests/runtime/test_bench_lockstep.py`` holds them equal to offline bit
for bit). Wall-clock figures depend on the machine's load (the host's stalls dominate the
p99s on this VM); the ratios, from alternating runs, much less.

A real-time figure is taken on a quiet machine only: the benchmark first waits (at most 5
minutes) for :func:`hil.timing.quiet.require_quiet` (every CPU >= 90 % idle over 5 s, no
host stall over 2 ms where SCHED_FIFO is permitted) and otherwise prints ``machine busy:
rerun`` and exits 3.

    .venv/bin/python benchmarks/bench_optimisations.py                  # 2 pairs each
    .venv/bin/python benchmarks/bench_optimisations.py --pairs 3 --only rt_priority
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "bench_configs" / "paper_mpc_realtime.toml"
HIL = [sys.executable, "-m", "hil.cli.main"]
OPTIMISATIONS: dict[str, tuple[tuple[list[str], str], tuple[list[str], str]]] = {
    # name: ((cli args, [timing] lines) on, (cli args, [timing] lines) off)
    "rt_priority": ((["--rt-priority", "80"], ""), ([], "")),
    "adaptive_spin": (([], "adaptive_spin = true\n"), ([], "adaptive_spin = false\n")),
    "statistics": (([], "statistics = false\n"), ([], "statistics = true\n")),
}
KEYS = ("lat_p50", "lat_p99", "tick_err_p99", "misses", "cpu_per_cycle")


def config_with(timing_lines: str, tmp: Path) -> Path:
    text = CONFIG.read_text(encoding="utf-8").replace(  # a scenario file: absolute from tmp
        'scenario = "scenarios/', f'scenario = "{CONFIG.parent.as_posix()}/scenarios/')
    text = text.replace("[timing]\n", f"[timing]\n{timing_lines}", 1)
    path = tmp / f"cfg_{abs(hash(timing_lines))}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def run(args: list[str], timing_lines: str, duration: float, tmp: Path) -> dict[str, float]:
    out = tmp / "run"
    cmd = [*HIL, "bench", str(config_with(timing_lines, tmp)), "--mode", "realtime",
           "--duration", repr(duration), "--out", str(out), "--no-progress", "--no-plots",
           *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=3600, check=False)
    if not (out / "timing.json").exists():
        raise SystemExit(f"bench failed (exit {proc.returncode}):\n{proc.stderr}")
    t = json.loads((out / "timing.json").read_text())
    nan = float("nan")
    lat, err = t["latency_us"], t.get("period_error_us") or {}
    return {"lat_p50": lat["p50"] if lat["p50"] is not None else nan,
            "lat_p99": lat["p99"] if lat["p99"] is not None else nan,
            "tick_err_p99": err.get("p99") if err.get("p99") is not None else nan,
            "misses": float(t["deadline_misses"]),
            "cpu_per_cycle": float(t.get("loop_cpu_per_cycle_us") or nan)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pairs", type=int, default=2, help="alternating on/off pairs")
    parser.add_argument("--duration", type=float, default=0.03,
                        help="simulated s per run (0.03 s = 1200 ticks = 12 s wall)")
    parser.add_argument("--only", choices=list(OPTIMISATIONS), nargs="+", default=None)
    args = parser.parse_args()
    names = args.only or list(OPTIMISATIONS)
    from hil.timing.quiet import require_quiet

    require_quiet()
    one, five, _ = os.getloadavg()
    cycles = round(args.duration / 25e-6)
    print(f"optimisations on/off: {args.pairs} alternating pairs each, {args.duration:g} s "
          f"simulated ({cycles} ticks of 10 ms); load average {one:.2f} {five:.2f} on "
          f"{os.cpu_count()} cores", flush=True)
    rows: dict[str, dict[str, list[dict[str, float]]]] = {}
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        for name in names:
            on, off = OPTIMISATIONS[name]
            rows[name] = {"on": [], "off": []}
            for i in range(args.pairs):
                order = (("on", on), ("off", off)) if i % 2 == 0 else (("off", off), ("on", on))
                for label, (cli, lines) in order:
                    r = run(cli, lines, args.duration, tmp)
                    rows[name][label].append(r)
                    print(f"  {name:14s} {label:3s} latency p50 {r['lat_p50']:6.0f} p99 "
                          f"{r['lat_p99']:7.0f} µs, tick error p99 {r['tick_err_p99']:6.0f} "
                          f"µs, misses {r['misses']:4.0f}, plant CPU "
                          f"{r['cpu_per_cycle']:6.1f} µs/cycle", flush=True)
    print(f"medians (µs; misses of {cycles} ticks), on / off and their ratio:")
    print(f"  {'optimisation':14s} {'':4s} {'lat p50':>8s} {'lat p99':>8s} {'tick p99':>9s} "
          f"{'misses':>7s} {'CPU/cycle':>10s}")
    for name in names:
        med = {label: {k: statistics.median(r[k] for r in rows[name][label]) for k in KEYS}
               for label in ("on", "off")}
        for label in ("on", "off"):
            m = med[label]
            print(f"  {name if label == 'on' else '':14s} {label:4s} {m['lat_p50']:8.0f} "
                  f"{m['lat_p99']:8.0f} {m['tick_err_p99']:9.0f} {m['misses']:7.0f} "
                  f"{m['cpu_per_cycle']:10.1f}")
        ratio = {k: (med["on"][k] / med["off"][k] if med["off"][k] else float("nan"))
                 for k in KEYS}
        print(f"  {'':14s} {'on/off':6s} {ratio['lat_p50']:6.2f} {ratio['lat_p99']:8.2f} "
              f"{ratio['tick_err_p99']:9.2f} {ratio['misses']:7.2f} "
              f"{ratio['cpu_per_cycle']:10.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
