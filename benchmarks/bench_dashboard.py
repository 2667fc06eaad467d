"""Does a ``hil dashboard`` attached to a running bench slow it down?

Starts one ``hil hub`` (the embedded python-can-remote hub), then alternates bench runs
on it without and with a ``hil dashboard`` process attached to the same hub. The
dashboard runs on a pseudo-terminal (100 x 30), so it really draws at its refresh rate
as it would in a terminal, and reads no keys.

Lockstep (default): the figure is ``loop_wall_s`` from each run's metrics.json (wall time
of the whole lockstep loop; a slower bus round trip shows up there). Real time
(``--mode realtime``): the measurement -> command latency p50 from the run's timing.json
(``latency_us.p50``), when the bench writes one.

``--attach process`` (default) attaches a separate ``hil dashboard`` process (one more hub
client; its CPU time during each run is reported too); ``--attach bench`` runs
``hil bench --dashboard`` instead (the dashboard inside the bench process, fed by its
monitor: no extra hub client), on a pseudo-terminal as well; ``--attach listener``
attaches a bare python-can client that only receives (the cost of one more hub client
alone, for comparison).

Prints every run, then per variant the median, min-max and interquartile spread, and the
ratio of the medians (with / without).

Example::

    .venv/bin/python benchmarks/bench_dashboard.py --runs 5
    .venv/bin/python benchmarks/bench_dashboard.py --mode realtime \\
        --config bench_configs/paper_mpc_realtime.toml --duration 0.05
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import os
import pty
import statistics
import struct
import subprocess
import sys
import tempfile
import termios
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from hil.link.hub import EmbeddedHub  # noqa: E402

if TYPE_CHECKING:
    from collections.abc import Iterator

HIL = [sys.executable, "-m", "hil.cli.main"]


def _pty() -> tuple[int, int]:
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 30, 100, 0, 0))
    return master, slave


def _drain_thread(master: int, drained: list[int]) -> threading.Thread:
    def drain() -> None:
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:
                return
            if not data:
                return
            drained[0] += len(data)

    thread = threading.Thread(target=drain, daemon=True)
    thread.start()
    return thread


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


LISTENER = """
import signal, sys, can
bus = can.Bus(interface="remote", channel=sys.argv[1], ignore_config=True)
print("x" * 4000, flush=True)
signal.signal(signal.SIGINT, lambda *a: sys.exit(0))
try:
    while True:
        bus.recv(0.5)
finally:
    bus.shutdown()
"""
"""A bare hub client that receives every frame and does nothing with it (--attach listener:
what one more hub client costs, without decoding or drawing)."""


@contextlib.contextmanager
def dashboard_process(channel: str, refresh: float, *,
                      listener: bool = False) -> Iterator[subprocess.Popen[bytes]]:
    """A ``hil dashboard`` on a pty (drained in a thread), stopped with SIGINT at exit."""
    master, slave = _pty()
    env = dict(os.environ, TERM="xterm-256color")
    cmd = ([sys.executable, "-c", LISTENER, channel] if listener else
           [*HIL, "dashboard", "-i", "remote", "-c", channel, "--no-keys",
            "--refresh", str(refresh)])
    proc = subprocess.Popen(
        cmd, stdin=subprocess.DEVNULL, stdout=slave, stderr=slave, env=env, close_fds=True)
    os.close(slave)
    drained = [0]
    thread = _drain_thread(master, drained)
    try:
        deadline = time.monotonic() + 30.0
        while drained[0] < 2000 and time.monotonic() < deadline:  # first frame drawn
            time.sleep(0.05)
        time.sleep(0.5)  # connected to the hub
        yield proc
    finally:
        proc.send_signal(2)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        os.close(master)
        thread.join(2)
        if drained[0] < 2000:
            print("warning: the dashboard drew (almost) nothing", file=sys.stderr)


def _latency_p50(out: Path) -> float | None:
    path = out / "timing.json"
    if not path.exists():
        return None
    report = json.loads(path.read_text())
    lat = report.get("latency_us") or {}
    p50 = lat.get("p50") if isinstance(lat, dict) else None
    return float(p50) if p50 is not None else None


def bench_once(config: str, channel: str, duration: float, mode: str, work: Path, *,
               dashboard: bool = False) -> float:
    """One ``hil bench`` run; ``dashboard``: with ``--dashboard``, on a pty."""
    out = work / f"run{time.monotonic_ns()}"
    cmd = [*HIL, "bench", config, "--out", str(out), "--duration", repr(duration),
           "-i", "remote", "-c", channel, "--no-progress"]
    if mode == "realtime":
        cmd += ["--mode", "realtime"]
    if dashboard:
        master, slave = _pty()
        drained = [0]
        env = dict(os.environ, TERM="xterm-256color")
        proc_pty = subprocess.Popen([*cmd, "--dashboard"], stdin=subprocess.DEVNULL,
                                    stdout=slave, stderr=slave, env=env, close_fds=True)
        os.close(slave)
        thread = _drain_thread(master, drained)
        code = proc_pty.wait(600)
        os.close(master)
        thread.join(2)
        stderr = ""
    else:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
        code, stderr = proc.returncode, proc.stderr
    # exit 1 = the run completed but a timing check failed: its figures still count
    if code not in (0, 1) or not (out / "metrics.json").exists():
        raise SystemExit(f"bench failed ({code}):\n{stderr[-2000:]}")
    if code == 1:
        print("  (a timing check failed in this run; its figures are used)", flush=True)
    if mode == "realtime":
        p50 = _latency_p50(out)
        if p50 is None:
            raise SystemExit(f"{out}/timing.json has no latency_us.p50 (real-time mode "
                             "not available in this build?)")
        return p50
    metrics = json.loads((out / "metrics.json").read_text())
    return float(metrics["loop_wall_s"])


def spread(values: list[float]) -> str:
    q = statistics.quantiles(values, n=4) if len(values) >= 2 else [values[0]] * 3
    return (f"median {statistics.median(values):.4g}  min {min(values):.4g}  "
            f"max {max(values):.4g}  IQR {q[0]:.4g}..{q[2]:.4g}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default=str(REPO / "bench_configs" /
                                                 "paper_mpc_position_designed.toml"))
    parser.add_argument("--runs", type=int, default=5, help="runs per variant (>= 5)")
    parser.add_argument("--duration", type=float, default=0.1, help="scenario seconds")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument("--refresh", type=float, default=10.0, help="dashboard refresh Hz")
    parser.add_argument("--warmup", type=int, default=1, help="unrecorded runs first")
    parser.add_argument("--attach", choices=("process", "bench", "listener"),
                        default="process",
                        help="a separate `hil dashboard` process on the hub, "
                        "`hil bench --dashboard`, or a bare receiving hub client for "
                        "comparison (default: %(default)s)")
    args = parser.parse_args(argv)
    if args.mode == "realtime":
        from hil.timing.quiet import require_quiet

        require_quiet()
    unit = "µs latency p50" if args.mode == "realtime" else "s loop_wall_s"
    results: dict[str, list[float]] = {"without": [], "with": []}
    cpu: list[float] = []
    with EmbeddedHub() as hub, tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        print(f"hub {hub.channel}; {args.runs} alternating runs per variant, "
              f"{args.mode}, --duration {args.duration}, attach {args.attach}, "
              f"config {args.config}")
        for _ in range(args.warmup):
            bench_once(args.config, hub.channel, args.duration, args.mode, work)
        for i in range(args.runs):
            order = ("without", "with") if i % 2 == 0 else ("with", "without")
            for variant in order:
                note = ""
                if variant == "with" and args.attach == "bench":
                    value = bench_once(args.config, hub.channel, args.duration, args.mode,
                                       work, dashboard=True)
                elif variant == "with":
                    with dashboard_process(hub.channel, args.refresh,
                                           listener=args.attach == "listener") as dash:
                        c0, t0 = cpu_seconds(dash.pid), time.monotonic()
                        value = bench_once(args.config, hub.channel, args.duration,
                                           args.mode, work)
                        share = (cpu_seconds(dash.pid) - c0) / (time.monotonic() - t0)
                        cpu.append(share)
                        note = f"  (dashboard CPU {share * 100:.0f} % of a core)"
                else:
                    value = bench_once(args.config, hub.channel, args.duration, args.mode,
                                       work)
                results[variant].append(value)
                print(f"  run {i + 1} {variant:>7} dashboard: {value:.4g} {unit}{note}",
                      flush=True)
    for variant in ("without", "with"):
        print(f"{variant:>7} dashboard: {spread(results[variant])} ({unit})")
    if cpu:
        print(f"dashboard process CPU during the runs: median {statistics.median(cpu) * 100:.0f}"
              f" % of one core (of {os.cpu_count()} cores)")
    ratio = statistics.median(results["with"]) / statistics.median(results["without"])
    print(f"ratio with/without (medians): {ratio:.3f}  ({(ratio - 1) * 100:+.1f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
