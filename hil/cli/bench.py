"""``hil bench``: plant and firmware as two processes over CAN, one scenario, one report."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from rich.table import Table

from hil.cli.busargs import add_bus_options, bus_settings, check_armed
from hil.cli.common import (
    add_config_argument,
    add_rt_priority_argument,
    check_realtime_config,
    load_config,
    progress_bar,
    stderr_console,
)
from hil.config import BenchMode
from hil.report.metrics import compute_metrics
from hil.report.outputs import prepare_out_dir, write_json, write_run
from hil.runtime.bench import EXIT_INTERRUPTED, bus_summary, run_bench
from hil.runtime.offline import simulate
from hil.runtime.rt import read_reports
from hil.timing.report import timing_report, tracking_violations

EPILOG = """\
examples:
  hil bench bench_configs/paper_mpc_position_designed.toml --out runs/bench
  hil bench bench_configs/paper_mpc_realtime.toml --mode realtime --out runs/rt
  hil bench bench_configs/paper_foc.toml --out runs/foc --log runs/foc/bus.blf
  hil bench bench_configs/paper_mpc_speed_p.toml -i socketcan -c vcan0 --out runs/vcan

interface 'auto' (the default [bus]) uses SocketCAN vcan0 where the kernel has it, else an
embedded python-can-remote hub on 127.0.0.1. Writes OUT/metrics.json (with "bus"),
OUT/timing.json, OUT/trace.npz, OUT/samples.npz and the node logs in OUT/nodes/. --log
records every frame (.blf, .asc, .log = candump, .csv, ... by python-can's can.Logger).
Exit code 1 when a timing threshold of [timing] is violated (named in timing.json).
"""


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil bench``."""
    parser = subparsers.add_parser(
        "bench", help="run plant and firmware as two processes over CAN",
        description="Start the firmware and plant processes on one bus (and a hub when "
        "needed), run the scenario, stop everything and write the same metrics and trace "
        "as `hil simulate`, plus timing statistics and checks.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_config_argument(parser)
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory")
    parser.add_argument("--mode", choices=[m.value for m in BenchMode], default=None,
                        help="override [timing] mode (default: the config's)")
    parser.add_argument("--time-scale", type=float, default=None, metavar="X",
                        help="override [timing] time_scale (real time: wall period = T x X)")
    add_rt_priority_argument(parser)
    parser.add_argument("--log", type=Path, default=None, metavar="FILE",
                        help="record every frame (.blf/.asc/.log/.csv ...)")
    parser.add_argument("--dashboard", action="store_true",
                        help="show the live dashboard while it runs (q quits)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_bus_options(parser)
    parser.set_defaults(func=run)


def summary_table(timing: dict[str, Any]) -> Table:
    """The timing summary printed after a run."""
    table = Table(title=f"timing ({timing['mode']}, {timing['cycles']} cycles)")
    table.add_column("wall µs")
    for col in ("min", "p50", "p99", "max"):
        table.add_column(col, justify="right")
    for key in ("period_us", "period_error_us", "latency_us", "compute_us"):
        row = timing[key]
        table.add_row(key.removesuffix("_us"),
                      *("-" if row[c] is None else f"{row[c]:.1f}"
                        for c in ("min", "p50", "p99", "max")))
    table.caption = (
        f"deadline misses {timing['deadline_misses']}, lost {timing['frames_lost']}, "
        f"corrupt {timing['frames_corrupt']}, duplicate {timing['frames_duplicate']}, "
        f"out of order {timing['frames_out_of_order']}: "
        + ("PASSED" if timing["passed"] else "FAILED: " + "; ".join(timing["violations"])))
    return table


def _overrides(args: argparse.Namespace, mode: BenchMode) -> list[str]:
    overrides = ["--mode", mode.value]
    if args.scenario is not None:
        overrides += ["--scenario", str(Path(args.scenario).resolve())]
    if args.duration is not None:
        overrides += ["--duration", repr(args.duration)]
    if args.seed is not None:
        overrides += ["--seed", str(args.seed)]
    if args.time_scale is not None:
        overrides += ["--time-scale", repr(args.time_scale)]
    if args.rt_priority is not None:
        overrides += ["--rt-priority", str(args.rt_priority)]
    if args.arm:
        overrides.append("--arm")
    return overrides


def run(args: argparse.Namespace) -> int:
    """Execute ``hil bench``."""
    config = load_config(args)
    mode = BenchMode(args.mode) if args.mode else config.timing.mode
    check_realtime_config(config, mode)
    settings = bus_settings(config.bus, args)
    if settings.interface != "auto":
        check_armed(settings, args.arm, "the bench's nodes")
    out = prepare_out_dir(args.out)
    console = stderr_console()
    kwargs: dict[str, Any] = {}
    dashboard = None
    if args.dashboard:
        from rich.console import Console  # noqa: PLC0415

        from hil.dashboard.app import LiveDashboard  # noqa: PLC0415
        from hil.link.bus import is_virtual  # noqa: PLC0415
        from hil.link.codec import Codec  # noqa: PLC0415

        virtual = settings.interface == "auto" or is_virtual(settings.interface,
                                                              settings.channel)
        dashboard = LiveDashboard(
            Codec(node_id=settings.node_id), title=config.name,
            console=Console(stderr=True),  # `hil bench --dashboard > metrics.json` still draws
            bitrate=None if virtual else settings.bitrate, fd=settings.fd,
            data_bitrate=None if virtual else settings.data_bitrate,
            control_period=config.control_period,
            nominal_period=(config.control_period * config.timing.time_scale
                            if mode is BenchMode.REALTIME else None))
        kwargs = {"on_message": dashboard.feed, "should_stop": lambda: dashboard.quit_requested}
    if dashboard is not None:
        with dashboard:
            outcome = run_bench(config, Path(args.config), out, settings,
                                overrides=_overrides(args, mode), log_file=args.log,
                                verbose=args.verbose > 0, **kwargs)
    else:
        with progress_bar(f"bench {config.name} ({mode.value})",
                          not args.no_progress) as progress:
            outcome = run_bench(config, Path(args.config), out, settings,
                                overrides=_overrides(args, mode), log_file=args.log,
                                progress=progress, verbose=args.verbose > 0,
                                on_started=lambda: console.print(
                                    f"bench: nodes running, {config.steps} steps"))
    console.print(f"bus: {outcome.interface} {outcome.channel} ({outcome.transport_reason})")
    metrics = compute_metrics(config, outcome.plant, outcome.samples, outcome.firmware,
                              outcome.loop_wall_s)
    metrics["bus"] = bus_summary(outcome)
    extra: list[str] = []
    if (mode is BenchMode.REALTIME and config.timing.max_tracking_ratio is not None
            and not outcome.interrupted and metrics["steps"] == config.steps):
        twin = simulate(config)
        twin_metrics = compute_metrics(config, twin.plant, twin.samples, twin.firmware,
                                       twin.loop_wall_s)
        metrics["offline_twin"] = {k: twin_metrics[k] for k in (
            "position_error_rms_rad", "speed_error_rms_rad_s", "position_error_max_rad")}
        extra = tracking_violations(metrics, twin_metrics, config.timing.max_tracking_ratio)
    timing = timing_report(config, mode, outcome.plant_timing, outcome.firmware,
                           outcome.firmware_link, frames_per_id=dict(outcome.monitor.frames),
                           wall_s=outcome.loop_wall_s, extra_violations=extra)
    timing["rt"] = read_reports(out / "nodes")
    write_run(out, config, metrics, outcome.plant, outcome.samples, outcome.firmware)
    write_json(out / "timing.json", timing)
    print(json.dumps(metrics, indent=2))
    console.print(summary_table(timing))
    if outcome.interrupted:
        print(f"interrupted after {metrics['steps']} steps; outputs written to {out}",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    if outcome.plant_timing.watchdog_tick >= 0 or not timing["passed"]:
        print("error: timing check failed: " + "; ".join(timing["violations"]), file=sys.stderr)
        return 1
    return 0
