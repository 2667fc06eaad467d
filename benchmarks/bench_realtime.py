"""Real-time mode on this machine's default transport: the smallest time scale that passes
in every one of N quiet runs in a row.

Each run measures ``hil probe`` (the link's echo round trip, the floor), then the paper
cycle of ``--config`` (default ``bench_configs/paper_mpc_realtime.toml``) in real time at
each of ``--scales`` (largest first) against every check of that config (zero lost/corrupt
frames, deadline misses <= 0.1 %, p99 latency <= the config's fraction of the wall period,
tracking within 2x of the offline twin). A target counts as met when it holds in all
``--runs`` (default 3) runs in a row (issue 30: quiet runs vary), so the benchmark prints,
per scale, the spread (min / median / max over the runs) of latency p50, p99 and deadline
misses and "passed in k of N"; then the smallest scale that passed in all runs, the echo
p50 / p99 of each run and the targets' ratios (hub: wall period <= 4x the echo p99 of the
same run; latency p50 <= 2x the echo p50), and the per-hop latency budget
(:mod:`hil.timing.hops`) of the smallest passing scale and of the first failing one.

    .venv/bin/python benchmarks/bench_realtime.py --runs 3 --scales 160 100 80 64 48
    .venv/bin/python benchmarks/bench_realtime.py --netns --runs 3 --scales 56 40 28
    .venv/bin/python benchmarks/bench_realtime.py --netns --runs 3 --scales 28 \\
        --config bench_configs/paper_mpc_realtime_700us.toml
    .venv/bin/python benchmarks/bench_realtime.py --netns --scales 28 --set spin_us=650
    .venv/bin/python benchmarks/bench_realtime.py --json runs/rt.json ...   # the figures
    .venv/bin/python benchmarks/bench_realtime.py --no-quiet-check --runs 1 --scales 400 \\
        --duration 0.005 --probe-count 200        # smoke on a busy machine (no figure)
    .venv/bin/python benchmarks/bench_realtime.py --stats-overhead 5   # statistics cost

``--rt-priority N`` (default 80 where SCHED_FIFO is permitted, else 0, and it says which)
is passed to every ``hil bench`` (it overrides the config's ``rt_priority``). ``--set
KEY=VALUE`` (repeatable, VALUE in TOML) overrides a ``[timing]`` key of the config for
every run, e.g. ``--set 'cpu_placement="none"'`` to measure without the CPU placement.

``--netns`` (root, or where unprivileged user namespaces are allowed) re-runs itself under
``unshare -n`` with only the loopback up (``ip link set lo up``, multicast routed on lo) and
runs ``hil probe`` and ``hil bench`` over python-can's ``udp_multicast`` there, never in the
main network namespace. The arming interlock counts udp_multicast as physical (it cannot
tell what else listens on a multicast group), so those runs pass ``--arm``.

A real-time figure is taken on a quiet machine only: before each run the benchmark waits
(at most 5 minutes, ``HIL_QUIET_MAX_WAIT_S``) for :func:`hil.timing.quiet.require_quiet`
(every CPU >= 90 % idle over 5 s, no host stall over 2 ms where SCHED_FIFO is permitted),
prints it and the load average before and after, and otherwise prints ``machine busy:
rerun`` and exits 3. ``--no-quiet-check`` skips that (to prove the benchmark runs on a busy
machine): every figure it prints is then marked ``NOT A QUIET-MACHINE FIGURE``.

Exit codes: 0 a scale passed in every run; 1 none did; 2 bad usage; 3 machine busy or a
run that could not start.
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
import tomllib
from pathlib import Path
from typing import Any

from hil.timing import hops
from hil.timing.quiet import load_average, require_quiet

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "bench_configs" / "paper_mpc_realtime.toml"
HIL = [sys.executable, "-m", "hil.cli.main"]
NETNS_ENV = "HIL_BENCH_NETNS"
MULTICAST_GROUP = "239.74.163.2"
NETNS_SETUP = "ip link set lo up && ip route add 224.0.0.0/4 dev lo"
DEFAULT_PRIORITY = 80
HUB_ECHO_RATIO = 4.0
"""Hub target: the smallest passing wall period <= 4x the echo p99 of the same run."""
LATENCY_ECHO_RATIO = 2.0
"""Latency p50 <= 2x the echo p50."""
NOT_QUIET = "NOT A QUIET-MACHINE FIGURE"
BUS: list[str] = []
"""Bus options passed to every ``hil`` command (``--netns``: udp_multicast, armed)."""


def fifo_permitted() -> bool:
    """Whether this process may use SCHED_FIFO (tried in a child: nothing changes here)."""
    probe = ("import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))")
    return subprocess.run([sys.executable, "-c", probe], capture_output=True,
                          check=False).returncode == 0


def probe(count: int) -> dict[str, float]:
    """``hil probe``: the echo round trip (µs)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "probe.json"
        proc = subprocess.run([*HIL, "probe", "--count", str(count), "--out", str(out), *BUS],
                              capture_output=True, text=True, timeout=600, check=False)
        if not out.exists():
            print(f"hil probe failed (exit {proc.returncode}):\n{proc.stderr}")
            raise SystemExit(3)
        rtt: dict[str, float] = json.loads(out.read_text())["rtt_us"]
        return rtt


def bench(scale: float, duration: float | None, config: Path, out: Path,
          priority: int | None) -> dict[str, Any]:
    """One ``hil bench`` real-time run: its ``timing.json`` plus exit, metrics, budget."""
    cmd = [*HIL, "bench", str(config), "--mode", "realtime", "--time-scale", str(scale),
           "--out", str(out), "--no-progress", "--no-plots", *BUS]
    if priority is not None:
        cmd += ["--rt-priority", str(priority)]
    if duration is not None:
        cmd += ["--duration", str(duration)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=3600, check=False)
    if not (out / "timing.json").exists():
        print(f"hil bench failed (exit {proc.returncode}):\n{proc.stderr}")
        raise SystemExit(2 if proc.returncode == 2 else 3)
    timing: dict[str, Any] = json.loads((out / "timing.json").read_text())
    timing["exit"] = proc.returncode
    timing["metrics"] = json.loads((out / "metrics.json").read_text())
    nodes = out / "nodes"
    if (nodes / hops.PLANT_HOPS).exists() and (nodes / hops.FIRMWARE_HOPS).exists():
        timing["hop_budget"] = hops.hop_budget(hops.hop_table(
            hops.load(nodes / hops.PLANT_HOPS), hops.load(nodes / hops.FIRMWARE_HOPS)))
    return timing


def derived_config(base: Path, overrides: dict[str, str], tmp: Path, name: str) -> Path:
    """``base`` with ``[timing]`` keys replaced by ``overrides`` (TOML values), written to
    ``tmp`` (the scenario file named absolutely: the copy is elsewhere)."""
    lines: list[str] = []
    section = ""
    for text in base.read_text(encoding="utf-8").splitlines():
        stripped = text.strip()
        if stripped.startswith("["):
            section = stripped
        key = stripped.partition("=")[0].strip()
        if section == "[timing]" and key in overrides:
            continue  # replaced below (its comment lines after it stay comments)
        absolute = f'"{base.parent.as_posix()}/scenarios/'
        lines.append(text.replace('"scenarios/', absolute, 1)
                     if stripped.startswith('scenario = "scenarios/') else text)
        if stripped == "[timing]":
            lines.extend(f"{k} = {v}" for k, v in overrides.items())
    path = tmp / f"{name}.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def parse_sets(items: list[str]) -> dict[str, str]:
    """``--set KEY=VALUE`` items as {key: TOML value} (a bad one: exit 2)."""
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        try:
            if not sep or not key.strip().isidentifier():
                raise ValueError("expected KEY=VALUE")
            tomllib.loads(f"v = {value}")
        except (ValueError, tomllib.TOMLDecodeError) as exc:
            print(f"--set {item!r}: {exc} (VALUE in TOML: 650, true, '\"none\"')",
                  file=sys.stderr)
            raise SystemExit(2) from None
        out[key.strip()] = value.strip()
    return out


def spread(values: list[float]) -> str:
    """min / median / max."""
    return (f"{min(values):.0f} / {statistics.median(values):.0f} / {max(values):.0f}"
            if values else "-")


def print_budget(title: str, t: dict[str, Any]) -> None:
    budget = t.get("hop_budget")
    print(f"  {title}:")
    if not isinstance(budget, dict):
        print("    (no per-hop timestamps in this run)")
        return
    for line in hops.format_budget(budget):
        print("    " + line)


def reexec_in_netns() -> int:
    """Run this script again inside a private network namespace (loopback only)."""
    unshare = shutil.which("unshare")
    if unshare is None or shutil.which("ip") is None:
        print("--netns needs unshare (util-linux) and ip (iproute2)", file=sys.stderr)
        return 2
    argv = [sys.executable, str(Path(__file__).resolve()), *sys.argv[1:]]
    env = {**os.environ, NETNS_ENV: "1"}
    proc = subprocess.run([unshare, "-n", "sh", "-c", NETNS_SETUP + ' && exec "$@"', "sh",
                           *argv], env=env, check=False)
    return proc.returncode


def stats_overhead(runs: int, scale: float, duration: float, tmp: Path,
                   priority: int | None) -> None:
    """Per-cycle CPU cost of the plant loop with and without statistics (alternating)."""
    on: list[float] = []
    off: list[float] = []
    for i in range(runs):
        for flag, sink in ((True, on), (False, off)) if i % 2 == 0 else (
                (False, off), (True, on)):
            config = derived_config(CONFIG, {"statistics": "true" if flag else "false",
                                             "spin_us": "0.0"}, tmp, f"stats_{flag}")
            t = bench(scale, duration, config, tmp / f"out{i}{flag}", priority)
            sink.append(float(t["loop_cpu_per_cycle_us"]))
    med_on, med_off = statistics.median(on), statistics.median(off)
    print(f"statistics overhead, {runs} alternating runs each, time scale {scale:g}, "
          f"{duration} s simulated:")
    print(f"  plant loop CPU per cycle with statistics    median {med_on:7.1f} µs  "
          f"(spread {min(on):.1f}-{max(on):.1f})")
    print(f"  plant loop CPU per cycle without statistics median {med_off:7.1f} µs  "
          f"(spread {min(off):.1f}-{max(off):.1f})")
    print(f"  ratio with/without = {med_on / med_off:.3f} "
          f"({(med_on / med_off - 1) * 100:+.1f} %)")


def row(scale: float, period_us: float, t: dict[str, Any]) -> str:
    lat, m = t["latency_us"], t["metrics"]
    twin = m.get("offline_twin", {}).get("position_error_rms_rad", float("nan"))
    verdict = "PASS" if t["passed"] else "fail: " + "; ".join(t["violations"])
    return (f"{scale:6g} {period_us:9.0f} {lat['p50']:8.0f} {lat['p99']:8.0f} "
            f"{lat['max']:8.0f} {t['deadline_misses']:7} {t['frames_lost']:5} "
            f"{m['position_error_rms_rad']:9.2e} {twin:9.2e}  {verdict}")


def summarise(scales: list[float], period_s: float, runs: list[dict[str, Any]],
              hub: bool, mark: str = "") -> dict[str, Any]:
    """The spread per scale, the smallest scale passing in all runs, the ratios, the
    budgets; printed and returned (``--json``)."""
    n = len(runs)
    per_scale: dict[str, Any] = {}
    print(f"\nover {n} run{'s' if n > 1 else ''} (min / median / max):{mark}")
    print(f"{'scale':>6} {'period µs':>9} {'latency p50':>17} {'latency p99':>20} "
          f"{'misses':>14}  verdict")
    smallest: float | None = None
    first_failing: float | None = None
    for scale in scales:
        results = [r["scales"][str(scale)] for r in runs]
        passed = sum(1 for t in results if t["passed"])
        p50 = [float(t["latency_us"]["p50"]) for t in results]
        p99 = [float(t["latency_us"]["p99"]) for t in results]
        misses = [float(t["deadline_misses"]) for t in results]
        per_scale[str(scale)] = {"passed_runs": passed, "runs": n, "latency_p50_us": p50,
                                 "latency_p99_us": p99, "deadline_misses": misses,
                                 "cycles": [t["cycles"] for t in results]}
        print(f"{scale:6g} {period_s * scale * 1e6:9.0f} {spread(p50):>17} {spread(p99):>20} "
              f"{spread(misses):>14}  passed in {passed} of {n}")
        if passed == n and first_failing is None:
            smallest = scale
        elif passed < n and first_failing is None:
            first_failing = scale
    echo50 = [float(r["echo_us"]["p50"]) for r in runs]
    echo99 = [float(r["echo_us"]["p99"]) for r in runs]
    print(f"echo round trip (hil probe) per run: p50 {', '.join(f'{v:.0f}' for v in echo50)}"
          f" µs; p99 {', '.join(f'{v:.0f}' for v in echo99)} µs")
    out: dict[str, Any] = {"per_scale": per_scale, "smallest_passing_scale": smallest,
                           "first_failing_scale": first_failing,
                           "echo_p50_us": echo50, "echo_p99_us": echo99}
    if smallest is None:
        print("smallest time scale passing in all runs: none")
    else:
        period = period_s * smallest * 1e6
        wall_ratio = [period / v for v in echo99]
        lat_ratio = [float(r["scales"][str(smallest)]["latency_us"]["p50"]) / e
                     for r, e in zip(runs, echo50, strict=True)]
        out.update(wall_period_us=period, wall_period_echo_p99_ratio=wall_ratio,
                   latency_p50_echo_p50_ratio=lat_ratio)
        print(f"smallest time scale passing in all {n} runs: {smallest:g} "
              f"(wall period {period:.0f} µs)")
        wall_ok = max(wall_ratio) <= HUB_ECHO_RATIO
        print(f"  wall period / echo p99 of the same run: {spread_ratio(wall_ratio)}"
              + (f" (hub target <= {HUB_ECHO_RATIO:g} x: {'met' if wall_ok else 'missed'})"
                 if hub else ""))
        lat_ok = max(lat_ratio) <= LATENCY_ECHO_RATIO
        print(f"  latency p50 / echo p50 of the same run: {spread_ratio(lat_ratio)} "
              f"(target <= {LATENCY_ECHO_RATIO:g} x: {'met' if lat_ok else 'missed'})")
    print("where the time goes (per-hop budget, the run with the highest latency p99):")
    for label, chosen in (("smallest passing", smallest), ("first failing", first_failing)):
        if chosen is None:
            print(f"  {label}: none")
            continue
        key = str(chosen)
        worst = max(range(n), key=lambda i: float(runs[i]["scales"][key]["latency_us"]["p99"]))
        t = runs[worst]["scales"][key]
        out[f"budget_{label.replace(' ', '_')}"] = t.get("hop_budget")
        print_budget(f"{label}: time scale {chosen:g}, run {worst + 1}", t)
    return out


def spread_ratio(values: list[float]) -> str:
    return (f"{min(values):.2f} / {statistics.median(values):.2f} / {max(values):.2f} x "
            "(min / median / max)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scales", type=float, nargs="+",
                        default=[400.0, 160.0, 100.0, 80.0, 64.0, 48.0],
                        help="time scales to run, largest first (wall period = 25 µs x S)")
    parser.add_argument("--runs", type=int, default=3,
                        help="runs in a row; a scale passes when it passes in all (default 3)")
    parser.add_argument("--config", type=Path, default=CONFIG,
                        help="bench config (default bench_configs/paper_mpc_realtime.toml)")
    parser.add_argument("--rt-priority", type=int, default=None, metavar="N",
                        help=f"SCHED_FIFO priority of the node loops (default "
                             f"{DEFAULT_PRIORITY} where permitted, else 0)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a [timing] key of the config (TOML value; repeatable)")
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated seconds (default: the full 0.35 s cycle)")
    parser.add_argument("--probe-count", type=int, default=3000)
    parser.add_argument("--netns", action="store_true",
                        help="run over udp_multicast inside a private network namespace "
                             "(unshare -n; loopback only)")
    parser.add_argument("--json", type=Path, default=None, metavar="FILE",
                        help="write every run's figures and the summary to FILE")
    parser.add_argument("--no-quiet-check", action="store_true",
                        help=f"skip the quiet-machine gate (a smoke run: output marked "
                             f"{NOT_QUIET!r})")
    parser.add_argument("--stats-overhead", type=int, default=0, metavar="RUNS",
                        help="only measure the statistics overhead with RUNS alternating runs")
    args = parser.parse_args()
    if args.runs < 1:
        parser.error("--runs must be >= 1")
    if not args.config.is_file():
        parser.error(f"--config {args.config}: no such file")
    if any(not s > 0 for s in args.scales):
        parser.error("--scales must be > 0")
    if args.rt_priority is not None and not 0 <= args.rt_priority <= 99:
        parser.error("--rt-priority must be 0..99")
    overrides = parse_sets(args.set)
    if args.netns and os.environ.get(NETNS_ENV) != "1":
        return reexec_in_netns()
    if args.netns:
        BUS.extend(["-i", "udp_multicast", "-c", MULTICAST_GROUP, "--arm"])
        print(f"transport: udp_multicast {MULTICAST_GROUP} in a private network namespace "
              "(armed: the interlock counts udp_multicast as physical)")
    else:
        print("transport: this machine's default (hil bench's auto: vcan0 or the embedded hub)")
    if args.no_quiet_check:
        print(f"quiet-machine check skipped (--no-quiet-check): {NOT_QUIET}")
    priority = args.rt_priority
    if priority is None:
        priority = DEFAULT_PRIORITY if fifo_permitted() else 0
        print(f"node loops at SCHED_FIFO {priority}" if priority else
              "SCHED_FIFO not permitted here (needs root or CAP_SYS_NICE): the node loops "
              "run at normal priority")
    from hil.config import BenchConfig

    base = BenchConfig.from_toml(args.config)
    placement = overrides.get("cpu_placement", json.dumps(base.timing.cpu_placement))
    print(f"config {args.config}; [timing] overrides {overrides or 'none'}; cpu_placement "
          f"{placement}; {os.cpu_count()} CPUs")
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        config = derived_config(args.config, overrides, tmp, "config") if overrides \
            else args.config
        if args.stats_overhead:
            if not args.no_quiet_check:
                require_quiet()
            stats_overhead(args.stats_overhead, 100.0, args.duration or 0.05, tmp, priority)
            return 0
        return measure(args, config, base.control_period, priority, tmp)


def measure(args: argparse.Namespace, config: Path, period_s: float, priority: int,
            tmp: Path) -> int:
    scales = sorted(set(args.scales), reverse=True)
    mark = f"  [{NOT_QUIET}]" if args.no_quiet_check else ""
    runs: list[dict[str, Any]] = []
    for i in range(args.runs):
        print(f"\nrun {i + 1} of {args.runs}{mark}")
        quiet = None
        if args.no_quiet_check:
            print(f"before: {load_average()}")
        else:
            quiet = require_quiet().describe()
        rtt = probe(args.probe_count)
        print(f"echo round trip (hil probe, {args.probe_count} pings): min {rtt['min']:.0f} "
              f"p50 {rtt['p50']:.0f} p99 {rtt['p99']:.0f} max {rtt['max']:.0f} µs")
        print(f"{'scale':>6} {'period µs':>9} {'lat p50':>8} {'lat p99':>8} {'lat max':>8} "
              f"{'misses':>7} {'lost':>5} {'pos rms':>9} {'twin':>9}  verdict")
        run: dict[str, Any] = {"echo_us": rtt, "quiet": quiet, "scales": {}}
        for scale in scales:
            t = bench(scale, args.duration, config, tmp / f"r{i}s{scale:g}", priority)
            print(row(scale, period_s * scale * 1e6, t), flush=True)
            run["scales"][str(scale)] = t
        run["load_after"] = load_average()
        print(f"after run {i + 1}: {run['load_after']}")
        runs.append(run)
    summary = summarise(scales, period_s, runs, hub=not args.netns, mark=mark)
    if args.no_quiet_check:
        print(f"({NOT_QUIET}: the quiet-machine check was skipped)")
    if args.json is not None:
        slim = [{**r, "scales": {s: {k: v for k, v in t.items() if k != "hop_budget"}
                                 for s, t in r["scales"].items()}} for r in runs]
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(
            {"config": str(args.config), "netns": args.netns, "rt_priority": priority,
             "overrides": args.set, "quiet_checked": not args.no_quiet_check,
             "duration_s": args.duration, "runs": slim, "summary": summary},
            indent=1, default=str), encoding="utf-8")
        print(f"wrote {args.json}")
    return 0 if summary["smallest_passing_scale"] is not None else 1


if __name__ == "__main__":
    sys.exit(main())
