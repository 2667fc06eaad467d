"""``hil simulate``: run a bench config offline (no bus) and write metrics and trace."""

from __future__ import annotations

import argparse
import json
import shutil
import time
from typing import Any

from hil.cli.common import add_config_argument, load_config, progress_bar
from hil.cli.faults_common import fault_latch_exit
from hil.cli.run_folder import report_ending, run_folder
from hil.ending import exit_code, ignore_signals
from hil.faults.report import latch_caused_by_fault
from hil.faults.run_faults import add_fault_section
from hil.faults.schedule import Mode
from hil.feasibility import cycle_feasibility, warn_if_infeasible
from hil.report.design import describe_design
from hil.report.metrics import table_metrics
from hil.report.outputs import write_run_tables
from hil.runtime.offline import FileSink, simulate

EPILOG = """\
examples:
  hil simulate bench_configs/paper_mpc_position_designed.toml --out runs/designed
  hil simulate bench_configs/paper_foc.toml --out runs/foc --duration 0.2 --seed 7
  hil simulate bench_configs/paper_mpc_speed_p.toml --out runs/p --no-progress
  hil simulate bench_configs/paper_mpc_position_designed.toml --out runs/drop \
      --fault drop@0:every=25,target=measurement
  hil simulate bench_configs/paper_foc.toml --out runs/f \
      --faults bench_configs/faults/drop_1_in_25.toml
  hil simulate bench_configs/small_24v_4pp.toml --out runs/small --explain

writes OUT/metrics.json, OUT/trace.npz (one row per control step), OUT/samples.npz
(true plant states every 5 µs) and OUT/manifest.json (effective config, command line, DBC
hash, code version, seed, ended_by); prints the metrics. The run streams to disk in chunks:
memory does not grow with --duration. Ctrl-C / SIGTERM / SIGHUP keep the steps completed
(exit 130 / 143 / 129); a second run on the same OUT is refused while one holds it (exit 2).
With a fault schedule metrics.json echoes it (fault_schedule) and reports each fault
(faults); a run that ends in a latch caused by a scheduled fault exits 0 when the reaction
met its bound, 1 when not.
"""


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil simulate``."""
    parser = subparsers.add_parser(
        "simulate", help="run a config offline (plant and firmware without a bus)",
        description="Run the scenario of CONFIG offline: the plant emulator and the firmware "
        "model called directly, exactly as the lockstep bench runs them over CAN.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_config_argument(parser)
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="output directory (created if needed; files overwritten)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--explain", action="store_true",
                        help="first print the design: the FOC gains or MPC weights with the "
                        "linearised loop's omega_n and zeta, the EKF covariances and the "
                        "cycle's peak current and voltage")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Execute ``hil simulate``."""
    config = load_config(args)
    config.faults.check_mode(Mode.OFFLINE)
    if args.explain:
        print("\n".join([*describe_design(config), *cycle_feasibility(config).describe()]))
    else:
        warn_if_infeasible(config)
    with run_folder(args, config, "simulate") as folder:
        out = folder.out
        work = out / ".simulate"
        sink = FileSink(work)
        try:
            with progress_bar(f"simulate {config.name}", not args.no_progress) as progress:
                result = simulate(config, progress, sink=sink)
        finally:
            sink.close()
        ignore_signals()  # the outputs of what ran are written whole
        folder.release_reserve()
        t0 = time.perf_counter()
        section: list[dict[str, Any]] = []
        latch = None
        ended_by = result.ended_by
        try:
            rows, samples, record = sink.tables()
            metrics = table_metrics(config, rows, samples, record, sink.leg_transitions,
                                    result.loop_wall_s, profile=result.profile,
                                    plant_intervals=result.plant_intervals)
            if config.faults:
                latch, section, explained = add_fault_section(
                    metrics, config, rows, samples, link_faults=result.link_faults,
                    physical=result.physical_faults, watchdog_step=result.watchdog_step,
                    interrupted=result.interrupted)
                ended_by = explained or ended_by
            write_run_tables(out, config, metrics, rows, samples, record, drive=result.drive)
            folder.manifest.finish(ended_by, metrics["steps"])
        finally:
            shutil.rmtree(work, ignore_errors=True)
    print(json.dumps(metrics, indent=2))
    print(f"start-up {result.startup_s:.2f} s (building plant and firmware, loading or "
          f"compiling kernels), loop {result.loop_wall_s * 1e3:.1f} ms for "
          f"{metrics['sim_time_s']:.3f} s simulated (real-time factor "
          f"{metrics['sim_time_s'] / max(result.loop_wall_s, 1e-9):.1f}); wrote {out}/"
          f"metrics.json, trace.npz, samples.npz, manifest.json in "
          f"{time.perf_counter() - t0:.2f} s")
    if result.interrupted:
        report_ending(f"interrupted after {metrics['steps']} steps ({result.ended_by.value}); "
                      f"outputs written to {out}")
        return exit_code(result.ended_by)
    if latch is not None and (result.watchdog_step >= 0 or latch_caused_by_fault(section)):
        return fault_latch_exit(section, round(latch.t_s / config.control_period))
    return exit_code(result.ended_by)
