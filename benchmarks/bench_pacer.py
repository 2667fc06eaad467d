"""The plant's pacer alone against cyclictest, same period, same priority, same run.

For each period (700 µs, 1 ms, 2.5 ms by default) it runs, in turn and alternating
rounds so the machine's drift hits all of them alike:

- ``cyclictest -m -p PRIO -i PERIOD -l N`` (Debian ``rt-tests``; installed with apt-get
  if absent and permitted),
- :class:`hil.timing.pacer.Pacer` with the fixed 300 µs spin margin (today's default),
- the same pacer with ``adaptive=True`` (margin from the observed oversleep),

each pacer in its own process with the real-time hygiene of :mod:`hil.runtime.rt`
(SCHED_FIFO at PRIO when permitted, ``mlockall``, timer slack 1 ns, gc frozen) and
``time.sleep`` as its poll (no bus). It prints the tick lateness p50 / p99 / max
(wall µs) and the pacer's own CPU share of one core (user + sys of the process over the
loop's wall time: all of it is waiting, there is no step).

Run::

    .venv/bin/python benchmarks/bench_pacer.py                 # 3 periods, 5000 ticks each
    .venv/bin/python benchmarks/bench_pacer.py --ticks 2000 --rounds 3 --periods-us 1000
    .venv/bin/python benchmarks/bench_pacer.py --no-quiet-check --ticks 200 --rounds 1  # smoke

It ends with issue 30's targets per period: the pacer's p99 against cyclictest's p99 (within
2x at 700 µs and 1 ms) and, at 1 ms, the pacer's waiting CPU (<= 35 % of a core), each
"met" or "missed", for the fixed and the adaptive margin.

A real-time figure is taken on a quiet machine only: the benchmark first waits (at most 5
minutes) for :func:`hil.timing.quiet.require_quiet` (every CPU >= 90 % idle over 5 s, no
host stall over 2 ms where SCHED_FIFO is permitted) and otherwise prints ``machine busy:
rerun`` and exits 3. ``--no-quiet-check`` skips it (a smoke on a busy machine): the output
is then marked ``NOT A QUIET-MACHINE FIGURE``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

NOT_QUIET = "NOT A QUIET-MACHINE FIGURE"
P99_RATIO = 2.0
"""The pacer's p99 within 2x of cyclictest's p99 (issue 30)."""
CPU_SHARE = 0.35
"""The pacer's waiting CPU at 1 ms: at most 35 % of a core (issue 30)."""


def child(period: float, ticks: int, priority: int, adaptive: bool) -> dict[str, object]:
    from hil.runtime.rt import RtSettings, apply_rt, gc_paused
    from hil.timing.pacer import Pacer

    report = apply_rt(RtSettings(priority=priority, lock_memory=True))
    pacer = Pacer(period, adaptive=adaptive)
    late = np.empty(ticks)
    sleep = time.sleep
    with gc_paused():
        r0 = resource.getrusage(resource.RUSAGE_SELF)
        w0 = time.perf_counter()
        pacer.start()
        for k in range(1, ticks + 1):
            late[k - 1] = pacer.wait(k, sleep)
        wall = time.perf_counter() - w0
        r1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    us = late * 1e6
    return {"p50_us": float(np.percentile(us, 50)), "p99_us": float(np.percentile(us, 99)),
            "max_us": float(us.max()), "cpu_share": cpu / wall, "rt": report.as_dict()}


def _ensure_cyclictest() -> str | None:
    path = shutil.which("cyclictest")
    if path is None and os.geteuid() == 0 and shutil.which("apt-get"):
        subprocess.run(["apt-get", "install", "-y", "-qq", "rt-tests"], check=False,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        path = shutil.which("cyclictest")
    return path


def cyclictest(path: str, period: float, ticks: int, priority: int) -> dict[str, object]:
    """cyclictest's own lateness figures from its JSON histogram (1 µs bins up to 20 ms)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "ct.json"
        cmd = [path, "-m", "-p", str(priority), "-i", str(round(period * 1e6)), "-l",
               str(ticks), "-q", "-h", "20000", f"--json={out}"]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        data = json.loads(out.read_text())
    thread = data["thread"]["0"]
    hist = sorted((int(k), int(v)) for k, v in thread["histogram"].items())
    values = np.repeat([b for b, _ in hist], [c for _, c in hist]).astype(float)
    n = int(thread["cycles"])
    # samples beyond the histogram's 20 ms range count at the reported max
    overflow = n - values.size
    if overflow > 0:
        values = np.concatenate([values, np.full(overflow, float(thread["max"]))])
    return {"p50_us": float(np.percentile(values, 50)), "p99_us": float(np.percentile(values, 99)),
            "max_us": float(thread["max"]), "cpu_share": float("nan")}


def _run_child(period: float, ticks: int, priority: int, adaptive: bool) -> dict[str, object]:
    cmd = [sys.executable, __file__, "--child", "--period", repr(period), "--ticks", str(ticks),
           "--priority", str(priority)] + (["--adaptive"] if adaptive else [])
    proc = subprocess.run(cmd, check=True, capture_output=True, text=True)
    result: dict[str, object] = json.loads(proc.stdout)
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--periods-us", type=float, nargs="+", default=[700.0, 1000.0, 2500.0])
    ap.add_argument("--ticks", type=int, default=5000)
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds per period")
    ap.add_argument("--priority", type=int, default=80)
    ap.add_argument("--no-quiet-check", action="store_true",
                    help=f"skip the quiet-machine gate (output marked {NOT_QUIET!r})")
    ap.add_argument("--json", type=Path, default=None, metavar="FILE",
                    help="write the rows (medians over the rounds) to FILE")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--period", type=float, help=argparse.SUPPRESS)
    ap.add_argument("--adaptive", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.period, args.ticks, args.priority, args.adaptive)))
        return 0
    from hil.timing.quiet import load_average, require_quiet

    if args.ticks < 1 or args.rounds < 1 or any(not p > 0 for p in args.periods_us):
        ap.error("--ticks, --rounds and --periods-us must be > 0")
    if args.no_quiet_check:
        print(f"quiet-machine check skipped (--no-quiet-check): {NOT_QUIET}\n"
              f"before: {load_average()}")
    else:
        require_quiet()
    ct = _ensure_cyclictest()
    if ct is None:
        print("cyclictest not found and not installable (apt-get install rt-tests)")
    print(f"ticks per run {args.ticks}, rounds {args.rounds}, priority {args.priority}, "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")
    rows = []
    for period_us in args.periods_us:
        period = period_us * 1e-6
        runs: dict[str, list[dict[str, object]]] = {"cyclictest": [], "pacer": [],
                                                    "pacer adaptive": []}
        for _ in range(args.rounds):
            if ct is not None:
                runs["cyclictest"].append(cyclictest(ct, period, args.ticks, args.priority))
            runs["pacer"].append(_run_child(period, args.ticks, args.priority, False))
            runs["pacer adaptive"].append(_run_child(period, args.ticks, args.priority, True))
        for name, results in runs.items():
            if not results:
                continue
            med = {k: float(np.median([float(r[k]) for r in results]))  # type: ignore[arg-type]
                   for k in ("p50_us", "p99_us", "max_us", "cpu_share")}
            rows.append((period_us, name, med))
        refused = runs["pacer"][0]["rt"]["refused"] if runs["pacer"] else {}  # type: ignore[index]
        if refused:
            print(f"  hygiene refused: {refused}")
    print()
    print("| period | what | lateness p50 / p99 / max (µs) | CPU share of one core |")
    print("|---|---|---|---|")
    for period_us, name, med in rows:
        cpu = "-" if np.isnan(med["cpu_share"]) else f"{100 * med['cpu_share']:.0f} %"
        print(f"| {period_us:.0f} µs | {name} | {med['p50_us']:.1f} / {med['p99_us']:.1f} / "
              f"{med['max_us']:.0f} | {cpu} |")
    print("\n(medians over the rounds of each run's p50, p99, max and CPU share)")
    targets(rows)
    if args.json is not None:
        args.json.write_text(json.dumps([{"period_us": p, "what": n, **m} for p, n, m in rows],
                                        indent=1), encoding="utf-8")
        print(f"wrote {args.json}")
    if args.no_quiet_check:
        print(f"({NOT_QUIET}; after: {load_average()})")
    return 0


def targets(rows: list[tuple[float, str, dict[str, float]]]) -> None:
    """Issue 30: the pacer's p99 within 2x of cyclictest's at 700 µs and 1 ms; its waiting
    CPU <= 35 % of a core at 1 ms."""
    print("issue 30 targets:")
    for period_us in sorted({p for p, _, _ in rows}):
        ct = next((m for p, n, m in rows if p == period_us and n == "cyclictest"), None)
        for p, name, med in rows:
            if p != period_us or name == "cyclictest":
                continue
            line = f"  {period_us:.0f} µs {name}:"
            if ct is not None and period_us in (700.0, 1000.0):
                ratio = med["p99_us"] / max(ct["p99_us"], 1.0)  # cyclictest bins are 1 µs
                line += (f" p99 {med['p99_us']:.1f} / cyclictest p99 {ct['p99_us']:.1f} = "
                         f"{ratio:.2f} x ({'met' if ratio <= P99_RATIO else 'missed'}, "
                         f"<= {P99_RATIO:g} x)")
            if period_us == 1000.0:
                cpu = med["cpu_share"]
                line += (f" waiting CPU {100 * cpu:.0f} % of a core "
                         f"({'met' if cpu <= CPU_SHARE else 'missed'}, "
                         f"<= {100 * CPU_SHARE:.0f} %)")
            print(line)


if __name__ == "__main__":
    raise SystemExit(main())
