"""Real-time mode on this machine's default transport: the smallest passing time scale.

Runs ``hil probe`` (the link's echo round trip, the floor), then the paper cycle of
``bench_configs/paper_mpc_realtime.toml`` in real time at decreasing time scales and
reports which pass all the config's checks (zero lost/corrupt frames, deadline misses
<= 0.1 %, p99 latency <= half the wall period, tracking within 2x of the offline twin).

    .venv/bin/python benchmarks/bench_realtime.py                 # full cycle, default scales
    .venv/bin/python benchmarks/bench_realtime.py --scales 400 200 100 --duration 0.1
    .venv/bin/python benchmarks/bench_realtime.py --stats-overhead 5   # statistics cost
    .venv/bin/python benchmarks/bench_realtime.py --netns --scales 56 40 28   # udp_multicast

When a scale fails, or the smallest passing one misses the targets (wall period <= 4x the
echo p99, latency p50 <= 2x the echo p50), it prints the per-hop latency budget of that run
(:mod:`hil.timing.hops`): where the time goes between the plant's measurement send and the
command's arrival.

``--netns`` (root, or where unprivileged user namespaces are allowed) re-runs itself under
``unshare -n`` with only the loopback up (``ip link set lo up``, multicast routed on lo) and
runs ``hil probe`` and ``hil bench`` over python-can's ``udp_multicast`` there, never in the
main network namespace. The arming interlock counts udp_multicast as physical (it cannot
tell what else listens on a multicast group), so those runs pass ``--arm``.

Figures are wall-clock and depend on the machine's load: the load average is printed
before and after.

A real-time figure is taken on a quiet machine only: the benchmark first waits (at most 5
minutes) for :func:`hil.timing.quiet.require_quiet` (every CPU >= 90 % idle over 5 s, no
host stall over 2 ms where SCHED_FIFO is permitted) and otherwise prints ``machine busy:
rerun`` and exits 3.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from hil.timing import hops
from hil.timing.quiet import require_quiet

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "bench_configs" / "paper_mpc_realtime.toml"
HIL = [sys.executable, "-m", "hil.cli.main"]
NETNS_ENV = "HIL_BENCH_NETNS"
MULTICAST_GROUP = "239.74.163.2"
NETNS_SETUP = "ip link set lo up && ip route add 224.0.0.0/4 dev lo"
BUS: list[str] = []
"""Bus options passed to every ``hil`` command (``--netns``: udp_multicast, armed)."""


def probe(count: int) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "probe.json"
        subprocess.run([*HIL, "probe", "--count", str(count), "--out", str(out), *BUS],
                       check=True, capture_output=True, timeout=600)
        rtt: dict[str, float] = json.loads(out.read_text())["rtt_us"]
        return rtt


def bench(scale: float, duration: float | None, config: Path, out: Path) -> dict[str, object]:
    cmd = [*HIL, "bench", str(config), "--mode", "realtime", "--time-scale", str(scale),
           "--out", str(out), "--no-progress", "--no-plots", *BUS]
    if duration is not None:
        cmd += ["--duration", str(duration)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=3600, check=False)
    if not (out / "timing.json").exists():
        raise SystemExit(f"bench failed (exit {proc.returncode}):\n{proc.stderr}")
    timing: dict[str, object] = json.loads((out / "timing.json").read_text())
    metrics = json.loads((out / "metrics.json").read_text())
    timing["exit"] = proc.returncode
    timing["metrics"] = metrics
    nodes = out / "nodes"
    if (nodes / hops.PLANT_HOPS).exists() and (nodes / hops.FIRMWARE_HOPS).exists():
        timing["hop_budget"] = hops.hop_budget(hops.hop_table(
            hops.load(nodes / hops.PLANT_HOPS), hops.load(nodes / hops.FIRMWARE_HOPS)))
    return timing


def load_average() -> str:
    one, five, fifteen = os.getloadavg()
    return (f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"
            + (" (loaded: figures are not the machine's own)" if one > 0.5 else ""))


def print_budget(scale: float, t: dict[str, object]) -> None:
    budget = t.get("hop_budget")
    print(f"  time scale {scale:g}:")
    if not isinstance(budget, dict):
        print("  (no per-hop timestamps in this run)")
        return
    for line in hops.format_budget(budget):
        print("  " + line)


def reexec_in_netns() -> int:
    """Run this script again inside a private network namespace (loopback only)."""
    unshare = shutil.which("unshare")
    if unshare is None or shutil.which("ip") is None:
        raise SystemExit("--netns needs unshare (util-linux) and ip (iproute2)")
    argv = [sys.executable, str(Path(__file__).resolve()), *sys.argv[1:]]
    env = {**os.environ, NETNS_ENV: "1"}
    proc = subprocess.run([unshare, "-n", "sh", "-c", NETNS_SETUP + ' && exec "$@"', "sh",
                           *argv], env=env, check=False)
    return proc.returncode


def with_statistics(flag: bool, tmp: Path) -> Path:
    text = CONFIG.read_text(encoding="utf-8").replace(  # scenario file: absolute from tmp
        'scenario = "scenarios/', f'scenario = "{CONFIG.parent.as_posix()}/scenarios/').replace(
        "[timing]\n", f"[timing]\nstatistics = {'true' if flag else 'false'}\nspin_us = 0.0\n")
    path = tmp / f"stats_{flag}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def stats_overhead(runs: int, scale: float, duration: float) -> None:
    """Per-cycle CPU cost of the plant loop with and without statistics (alternating)."""
    on: list[float] = []
    off: list[float] = []
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        for i in range(runs):
            for flag, sink in ((True, on), (False, off)) if i % 2 == 0 else (
                    (False, off), (True, on)):
                t = bench(scale, duration, with_statistics(flag, tmp), tmp / "out")
                sink.append(float(t["loop_cpu_per_cycle_us"]))  # type: ignore[arg-type]
    med_on, med_off = statistics.median(on), statistics.median(off)
    print(f"statistics overhead, {runs} alternating runs each, time scale {scale:g}, "
          f"{duration} s simulated:")
    print(f"  plant loop CPU per cycle with statistics    median {med_on:7.1f} µs  "
          f"(spread {min(on):.1f}-{max(on):.1f})")
    print(f"  plant loop CPU per cycle without statistics median {med_off:7.1f} µs  "
          f"(spread {min(off):.1f}-{max(off):.1f})")
    print(f"  ratio with/without = {med_on / med_off:.3f} "
          f"({(med_on / med_off - 1) * 100:+.1f} %)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scales", type=float, nargs="+",
                        default=[800.0, 400.0, 300.0, 200.0, 150.0, 100.0])
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated seconds (default: the full 0.35 s cycle)")
    parser.add_argument("--probe-count", type=int, default=3000)
    parser.add_argument("--netns", action="store_true",
                        help="run over udp_multicast inside a private network namespace "
                             "(unshare -n; loopback only)")
    parser.add_argument("--stats-overhead", type=int, default=0, metavar="RUNS",
                        help="only measure the statistics overhead with RUNS alternating runs")
    args = parser.parse_args()
    if os.environ.get(NETNS_ENV) != "1":  # the netns re-run was checked before it started
        require_quiet()
    if args.netns and os.environ.get(NETNS_ENV) != "1":
        return reexec_in_netns()
    if args.netns:
        BUS.extend(["-i", "udp_multicast", "-c", MULTICAST_GROUP, "--arm"])
        print(f"transport: udp_multicast {MULTICAST_GROUP} in a private network namespace "
              "(armed: the interlock counts udp_multicast as physical)")
    print(load_average())
    if args.stats_overhead:
        stats_overhead(args.stats_overhead, 100.0, args.duration or 0.05)
        return 0
    rtt = probe(args.probe_count)
    print(f"echo round trip (hil probe, {args.probe_count} pings): min {rtt['min']:.0f} "
          f"p50 {rtt['p50']:.0f} p99 {rtt['p99']:.0f} max {rtt['max']:.0f} µs")
    print(f"{'scale':>6} {'period µs':>9} {'lat p50':>8} {'lat p99':>8} {'lat max':>8} "
          f"{'misses':>7} {'lost':>5} {'pos rms':>9} {'twin':>9}  verdict")
    smallest = None
    results: dict[float, dict[str, object]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for scale in sorted(args.scales, reverse=True):
            t = bench(scale, args.duration, CONFIG, Path(tmp) / f"s{scale:g}")
            lat = t["latency_us"]
            m = t["metrics"]
            assert isinstance(lat, dict)
            assert isinstance(m, dict)
            twin = m.get("offline_twin", {}).get("position_error_rms_rad", float("nan"))
            verdict = "PASS" if t["passed"] else "fail: " + "; ".join(t["violations"])  # type: ignore[arg-type]
            print(f"{scale:6g} {25 * scale:9.0f} {lat['p50']:8.0f} {lat['p99']:8.0f} "
                  f"{lat['max']:8.0f} {t['deadline_misses']:7} {t['frames_lost']:5} "
                  f"{m['position_error_rms_rad']:9.2e} {twin:9.2e}  {verdict}")
            results[scale] = t
            if t["passed"]:
                smallest = scale
    print(f"smallest passing time scale: {smallest if smallest is not None else 'none'}")
    missed: list[float] = [s for s, t in results.items() if not t["passed"]]
    if smallest is not None:
        ratio = 25 * smallest / rtt["p99"]
        lat = results[smallest]["latency_us"]
        assert isinstance(lat, dict)
        p50_ratio = lat["p50"] / rtt["p50"]
        print(f"  wall period {25 * smallest:.0f} µs against the echo p99 {rtt['p99']:.0f} µs "
              f"= {ratio:.1f} x (target <= 4 x); latency p50 {lat['p50']:.0f} µs against the "
              f"echo p50 {rtt['p50']:.0f} µs = {p50_ratio:.1f} x (target <= 2 x)")
        if ratio > 4.0 or p50_ratio > 2.0:
            missed.append(smallest)
    if missed:
        print("targets missed; where the time goes:")
        for scale in sorted(set(missed), reverse=True):
            print_budget(scale, results[scale])
    print(load_average())
    return 0 if smallest is not None else 1


if __name__ == "__main__":
    sys.exit(main())
