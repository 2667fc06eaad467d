"""``hil bench``: plant and firmware as two processes over CAN, one scenario, one report."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hil.cli.busargs import add_bus_options, bus_settings, check_armed
from hil.cli.common import add_config_argument, load_config, progress_bar, stderr_console
from hil.config import BenchMode
from hil.errors import ConfigError
from hil.report.metrics import compute_metrics
from hil.report.outputs import prepare_out_dir, write_run
from hil.runtime.bench import EXIT_INTERRUPTED, bus_summary, run_bench

EPILOG = """\
examples:
  hil bench bench_configs/paper_mpc_position_designed.toml --out runs/bench
  hil bench bench_configs/paper_foc.toml --out runs/foc --log runs/foc/bus.blf
  hil bench bench_configs/paper_mpc_speed_p.toml -i socketcan -c vcan0 --out runs/vcan

interface 'auto' (the default [bus]) uses SocketCAN vcan0 where the kernel has it, else an
embedded python-can-remote hub on 127.0.0.1. Writes OUT/metrics.json (with "bus"),
OUT/trace.npz, OUT/samples.npz and the node logs in OUT/nodes/. --log records every frame
(.blf, .asc, .log = candump, .csv, ... by python-can's can.Logger).
"""


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil bench``."""
    parser = subparsers.add_parser(
        "bench", help="run plant and firmware as two processes over CAN",
        description="Start the firmware and plant processes on one bus (and a hub when "
        "needed), run the scenario, stop everything and write the same metrics and trace "
        "as `hil simulate`.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_config_argument(parser)
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory")
    parser.add_argument("--mode", choices=[m.value for m in BenchMode], default=None,
                        help="override [timing] mode (default: the config's, lockstep)")
    parser.add_argument("--log", type=Path, default=None, metavar="FILE",
                        help="record every frame (.blf/.asc/.log/.csv ...)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_bus_options(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Execute ``hil bench``."""
    config = load_config(args)
    mode = BenchMode(args.mode) if args.mode else config.timing.mode
    if mode is BenchMode.REALTIME:
        raise ConfigError("real-time mode is not available yet: use --mode lockstep")
    settings = bus_settings(config.bus, args)
    if settings.interface != "auto":
        check_armed(settings, args.arm, "the bench's nodes")
    out = prepare_out_dir(args.out)
    overrides: list[str] = []
    if args.duration is not None:
        overrides += ["--duration", repr(args.duration)]
    if args.seed is not None:
        overrides += ["--seed", str(args.seed)]
    if args.arm:
        overrides.append("--arm")
    console = stderr_console()
    with progress_bar(f"bench {config.name}", not args.no_progress) as progress:
        outcome = run_bench(config, Path(args.config), out, settings, overrides=overrides,
                            log_file=args.log, progress=progress, verbose=args.verbose > 0)
    console.print(f"bus: {outcome.interface} {outcome.channel} ({outcome.transport_reason})")
    metrics = compute_metrics(config, outcome.plant, outcome.samples, outcome.firmware,
                              outcome.loop_wall_s)
    metrics["bus"] = bus_summary(outcome)
    write_run(out, config, metrics, outcome.plant, outcome.samples, outcome.firmware)
    print(json.dumps(metrics, indent=2))
    if outcome.interrupted:
        print(f"interrupted after {metrics['steps']} steps; outputs written to {out}",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0
