"""SYNC -> TPDO latency of `hil drive`, beside the link's echo floor (`hil probe`).

A master on the same bus switches the drive's TPDO1 (statusword + position actual) to
synchronous type 1, starts the node and sends SYNC every 1, 2 and 4 ms on the wall clock;
each SYNC is answered by one TPDO1. Per period it prints the latency from the SYNC's send to
the TPDO's reception (p50 / p99 / max, µs) and the share of late periods (the answer came
after the next SYNC was due, or never), beside ``hil probe``'s echo round trip of the same
transport in the same run (the floor any answer sits on).

    .venv/bin/python benchmarks/bench_canopen.py                    # embedded hub, 10 s each
    .venv/bin/python benchmarks/bench_canopen.py --periods 1 --seconds 2
    .venv/bin/python benchmarks/bench_canopen.py --netns            # udp_multicast, private netns

``--netns`` re-runs itself under ``unshare -n`` with only the loopback up and multicast routed
on it, as ``benchmarks/bench_realtime.py --netns`` does (root, or unprivileged user
namespaces); udp_multicast counts as physical for the arming check, so the drive gets
``--arm`` there.

Figures are wall-clock: the benchmark first waits for the shared quiet-machine check
(:func:`hil.timing.quiet.require_quiet`; ``machine busy: rerun``, exit 3, otherwise) and
prints the load average before and after. ``--no-quiet`` skips the wait for a smoke run of
the script itself; its figures are then marked as not results.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import can
import canopen
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "bench_configs" / "paper_mpc_position_designed.toml"
EDS = ROOT / "dbc" / "hil_drive.eds"
HIL = [sys.executable, "-m", "hil.cli.main"]
NODE = 5
NETNS_ENV = "HIL_BENCH_CANOPEN_NETNS"
MULTICAST_GROUP = "239.74.163.3"
NETNS_SETUP = "ip link set lo up && ip route add 224.0.0.0/4 dev lo"


def load_average() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"


def probe(bus: list[str], count: int) -> dict[str, float]:
    """``hil probe``'s echo round trip on the same transport, µs."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "probe.json"
        subprocess.run([*HIL, "probe", "--count", str(count), "--out", str(out), *bus],
                       check=True, capture_output=True, timeout=600)
        rtt: dict[str, float] = json.loads(out.read_text())["rtt_us"]
        return rtt


def measure(network: canopen.Network, period: float, seconds: float) -> dict[str, float]:
    """SYNC every ``period`` s for ``seconds``: latency figures of the TPDO1 answers."""
    count = round(seconds / period)
    sent = np.full(count, np.nan)
    got = np.full(count, np.nan)
    received = 0
    lock = threading.Lock()

    def on_tpdo(_cob: int, _data: bytearray, _t: float) -> None:
        nonlocal received
        now = time.perf_counter()
        with lock:
            if received < count:
                got[received] = now
            received += 1

    network.subscribe(0x180 + NODE, on_tpdo)
    time.sleep(0.2)
    with lock:
        received = 0
    t0 = time.perf_counter() + 0.01
    for n in range(count):
        due = t0 + n * period
        while (left := due - time.perf_counter()) > 0:
            time.sleep(min(left, 0.0005) if left > 0.0006 else 0)
        sent[n] = time.perf_counter()
        network.send_message(0x80, b"")
    time.sleep(0.2)
    network.unsubscribe(0x180 + NODE, on_tpdo)
    latency = (got - sent) * 1e6
    late = np.isnan(latency) | (latency > period * 1e6)
    ok = latency[~np.isnan(latency)]
    return {"periods": count, "p50_us": float(np.percentile(ok, 50)) if ok.size else np.nan,
            "p99_us": float(np.percentile(ok, 99)) if ok.size else np.nan,
            "max_us": float(ok.max()) if ok.size else np.nan,
            "late_share": float(late.mean())}


def run(bus_args: list[str], master_bus: dict[str, str], periods: list[float],
        seconds: float) -> None:
    rtt = probe(bus_args, 2000)
    drive = subprocess.Popen([*HIL, "drive", str(CONFIG), "--node-id", str(NODE), *bus_args],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    network = canopen.Network(can.Bus(**master_bus))
    network.connect()
    try:
        node = canopen.RemoteNode(NODE, str(EDS))
        network.add_node(node)
        node.nmt.wait_for_heartbeat(600)
        node.sdo[0x1800][2].raw = 1  # TPDO1: every SYNC
        node.nmt.state = "OPERATIONAL"
        print(f"echo floor (hil probe): p50 {rtt['p50']:.0f} µs, p99 {rtt['p99']:.0f} µs, "
              f"max {rtt['max']:.0f} µs")
        print("| SYNC period | periods | SYNC->TPDO p50 µs | p99 µs | max µs | late |")
        print("|---|---|---|---|---|---|")
        for ms in periods:
            node.sdo[0x1006].raw = round(ms * 1000)
            r = measure(network, ms * 1e-3, seconds)
            print(f"| {ms:g} ms | {r['periods']:.0f} | {r['p50_us']:.0f} | {r['p99_us']:.0f} "
                  f"| {r['max_us']:.0f} | {100 * r['late_share']:.2f} % |", flush=True)
    finally:
        network.disconnect()
        drive.terminate()
        drive.wait(60)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--periods", type=float, nargs="+", default=[1.0, 2.0, 4.0],
                        metavar="MS", help="SYNC periods, ms (default: 1 2 4)")
    parser.add_argument("--seconds", type=float, default=10.0,
                        help="SYNCs sent per period, s (default: %(default)s)")
    parser.add_argument("--netns", action="store_true",
                        help="udp_multicast in a private network namespace")
    parser.add_argument("--no-quiet", action="store_true",
                        help="skip the quiet-machine wait (a smoke run: no results)")
    args = parser.parse_args()
    if args.netns and os.environ.get(NETNS_ENV) != "1":
        unshare = shutil.which("unshare")
        if unshare is None:
            raise SystemExit("--netns needs unshare (util-linux)")
        argv = " ".join([sys.executable, *sys.argv])
        env = {**os.environ, NETNS_ENV: "1"}
        return subprocess.run([unshare, "-rn", "sh", "-c", f"{NETNS_SETUP} && exec {argv}"],
                              env=env, check=False).returncode
    if args.no_quiet:
        print(f"before: {load_average()} (--no-quiet: a smoke run, figures are not results)")
    else:
        from hil.timing.quiet import require_quiet

        require_quiet()
    if args.netns:
        bus = ["-i", "udp_multicast", "-c", MULTICAST_GROUP, "--arm"]
        master = {"interface": "udp_multicast", "channel": MULTICAST_GROUP}
        print("transport: udp_multicast in a private network namespace")
        run(bus, master, args.periods, args.seconds)
    else:
        from hil.link.hub import EmbeddedHub

        with EmbeddedHub() as hub:
            print(f"transport: embedded hub {hub.channel}")
            run(["-i", "remote", "-c", hub.channel],
                {"interface": "remote", "channel": hub.channel}, args.periods, args.seconds)
    if args.no_quiet:
        print(f"after: {load_average()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
