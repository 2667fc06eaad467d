"""``hil probe``: the echo round trip of the configured bus (the floor bench timings sit on)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rich.table import Table

from hil.cli.busargs import (
    add_bus_options,
    bus_settings,
    open_armed_bus,
    refuse_in_process_bus,
)
from hil.cli.common import stderr_console
from hil.config import BenchConfig, BusSettings, e2e_key_of
from hil.errors import ConfigError
from hil.link.codec import Codec
from hil.runtime.probe import probe, run_echo
from hil.store.files import write_json
from hil.timing.suggest import suggest_time_scale

EPILOG = """\
examples:
  hil probe                                   # auto: vcan0 or an embedded hub
  hil probe bench_configs/paper_mpc_realtime.toml --count 5000 --out runs/probe.json
  hil probe -i remote -c ws://127.0.0.1:47000/ --interval-us 500
  hil probe -i pcan -c PCAN_USBBUS1 -b 1000000 --arm   # sends measurement/gate frames!
  hil probe bench_configs/paper_mpc_realtime.toml --suggest   # smallest time_scale estimate

starts an echo node (a child `hil probe --echo`) that answers every Measurement frame
with a GateCommand, and prints min/p50/p99/max of the round trip in wall µs.
"""


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil probe``."""
    parser = subparsers.add_parser(
        "probe", help="measure the bus's echo round trip",
        description="Measure the measurement -> command round trip of the bus with a trivial "
        "echo node, so bench latencies can be read against the link's own floor.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("config", metavar="CONFIG", nargs="?", default=None,
                        help="bench config whose [bus] to use (default: auto)")
    parser.add_argument("--count", type=int, default=2000, help="pings (default: %(default)s)")
    parser.add_argument("--interval-us", type=float, default=1000.0,
                        help="wall µs between pings (default: %(default)s)")
    parser.add_argument("--out", type=Path, default=None, metavar="FILE",
                        help="also write the result as JSON")
    parser.add_argument("--suggest", action="store_true",
                        help="propose the smallest [timing] time_scale whose wall period "
                        "these round trips allow under CONFIG's thresholds (x1.5 margin)")
    parser.add_argument("--overhead", type=float, default=1.5, metavar="X",
                        help="with --suggest: bench latency / echo latency "
                        "(default: %(default)s)")
    parser.add_argument("--echo", action="store_true", help="run as the echo node")
    add_bus_options(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Execute ``hil probe``."""
    config = BenchConfig.from_toml(args.config) if args.config else None
    if args.suggest and config is None:
        raise ConfigError("hil probe --suggest needs CONFIG (its [timing] thresholds)")
    if args.count < 100 and args.suggest:
        raise ConfigError(f"--suggest needs --count >= 100, got {args.count}")
    if not args.count > 0 or not args.interval_us > 0 or not args.overhead > 0:
        raise ConfigError("--count, --interval-us and --overhead must be > 0")
    base = config.bus if config is not None else BusSettings()
    settings = bus_settings(base, args, where=f"{args.config or 'default'}: [bus]")
    refuse_in_process_bus(settings, "hil probe (its echo node)")
    if args.echo:
        bus = open_armed_bus(settings, armed=args.arm, what="the echo's gate frames")
        try:
            run_echo(bus, Codec(node_id=settings.node_id, e2e_key=e2e_key_of(settings)))
        finally:
            bus.shutdown()
        return 0
    result = probe(settings, count=args.count, interval=args.interval_us * 1e-6,
                   armed=args.arm)
    table = Table(title=f"echo round trip on {result['interface']} {result['channel']}")
    for col in ("pings", "lost", "min µs", "p50 µs", "p99 µs", "max µs"):
        table.add_column(col, justify="right")
    rtt = result["rtt_us"]
    table.add_row(str(result["count"]), str(result["lost"]),
                  *("-" if rtt[c] is None else f"{rtt[c]:.0f}" for c in ("min", "p50", "p99",
                                                                          "max")))
    stderr_console().print(table)
    samples = result.pop("samples_us")
    if args.suggest and config is not None:
        t = config.timing
        s = suggest_time_scale(samples, control_period=config.control_period,
                               max_deadline_miss_ratio=t.max_deadline_miss_ratio,
                               max_latency_p99_period_ratio=t.max_latency_p99_period_ratio,
                               max_latency_p99_us=t.max_latency_p99_us,
                               overhead=args.overhead)
        result["suggestion"] = {"time_scale": s.time_scale, "min_period_us": s.min_period_us,
                                "limiting": s.limiting, "needs_us": s.needs_us,
                                "feasible": s.feasible, "overhead": args.overhead,
                                "margin": 1.5}
        console = stderr_console()
        for name, need in s.needs_us.items():
            console.print(f"  {name}: needs a wall period >= {need:.0f} µs")
        if not s.feasible:
            console.print(f"  max_latency_p99_us = {t.max_latency_p99_us:g} cannot be met: "
                          "no time scale helps")
        console.print(f"suggested time_scale = {s.time_scale:g} (wall period "
                      f"{s.time_scale * config.control_period * 1e6:.0f} µs; smallest "
                      f"{s.min_period_us:.0f} µs set by {s.limiting}, x1.5 margin)")
    if args.out is not None:
        write_json(args.out, result)
    print(json.dumps(result["rtt_us"]))
    return 0 if result["lost"] == 0 else 3
