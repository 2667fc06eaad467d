"""``hil bench``: plant and firmware as two processes over CAN, one scenario, one report."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import secrets
import shutil
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import numpy as np
from rich.console import Console
from rich.table import Table

from hil.cli.busargs import add_bus_options, bus_settings, refuse_in_process_bus
from hil.cli.common import (
    EFFECTIVE_CONFIG_FILE,
    EFFECTIVE_CONFIG_OPTION,
    add_config_argument,
    add_log_options,
    add_rt_priority_argument,
    check_realtime_config,
    load_config,
    log_time_of,
    progress_bar,
    save_effective_config,
    stderr_console,
    with_mode,
)
from hil.cli.faults_common import fault_latch_exit, run_latch, section_latch_s
from hil.cli.recover import killed_run, recorded_argv
from hil.cli.run_folder import RunFolder, report_ending, run_folder
from hil.config import BenchMode, e2e_key_of
from hil.ending import EndReason, exit_code
from hil.errors import ConfigError
from hil.faults.report import (
    fault_section,
    latch_caused_by_fault,
    latch_met_bounds,
    scheduled_miss_ticks,
    sum_injected,
)
from hil.faults.schedule import FaultKind
from hil.faults.schedule import Mode as FaultMode
from hil.feasibility import warn_if_infeasible
from hil.link.catalogue import check_sensors_fit
from hil.link.codec import Codec
from hil.link.e2e import E2E_KEY_MAX
from hil.link.receiver import FrameReceiver
from hil.plant import layout as lay
from hil.plant.layout import SAMPLE_FIELDS
from hil.report.metrics import table_metrics
from hil.report.outputs import write_run_tables
from hil.runtime.bench import BenchOutcome, bus_summary, node_fault_records, run_bench
from hil.runtime.manifest import Manifest
from hil.runtime.offline import FileSink, simulate
from hil.runtime.rt import read_reports, refusal_lines
from hil.store.files import OutDirLock, check_output_file, write_json
from hil.store.records import (
    CellColumn,
    FileTable,
    FirmwareRecord,
    NodeTables,
    TableColumns,
    peak_rss_mib,
)
from hil.timing.report import mark_completion, timing_report, tracking_violations
from hil.timing.stalls import StallWatchers, explain_misses, host_report, merged

if TYPE_CHECKING:
    from hil.config import BenchConfig, BusSettings
    from hil.link.recording import LogTime
    from hil.store.records import Table as RecordTable

logger = logging.getLogger(__name__)

EPILOG = """\
examples:
  hil bench bench_configs/paper_mpc_position_designed.toml --out runs/bench
  hil bench bench_configs/paper_mpc_realtime.toml --mode realtime --out runs/rt
  hil bench bench_configs/paper_mpc_realtime.toml --mode realtime --out runs/rt --watch-host
  hil bench bench_configs/paper_foc.toml --out runs/foc --log runs/foc/bus.blf
  hil bench bench_configs/paper_mpc_speed_p.toml -i socketcan -c vcan0 --out runs/vcan
  hil bench bench_configs/paper_mpc_position_designed.toml --out runs/drop \
      --fault drop@0:every=25,target=measurement
  hil bench --recover runs/bench      # the outputs of a run whose hil bench was killed

interface 'auto' (the default [bus]) uses SocketCAN vcan0 where the kernel has it, else an
embedded python-can-remote hub on 127.0.0.1. Writes OUT/metrics.json (with "bus"),
OUT/timing.json (with "ended_by"), OUT/trace.npz, OUT/samples.npz, OUT/manifest.json and the
nodes' streamed tables and logs in OUT/nodes/. --log records every frame with python-can's
writers (.blf .asc .log=candump .csv .trc .db .mf4), stamped with simulated time in
lockstep (--log-time wall for wall-clock time), finalised however the run ends.
Whatever ends the run, the outputs hold the steps completed; timing.json "completed" is
false (and "passed" false) on every run that did not complete its steps. After kill -9 of
hil bench itself, --recover OUT (or hil report OUT) assembles them (ended_by "killed"); a
new run into that OUT is refused until then. Frames of another sender on the bus are
counted (unexplained out of order / duplicate, second_sender) and fail the checks. Exit
codes: 0 passed, 1 a
timing threshold of [timing] violated (named in timing.json), 2 bad input or OUT in use
by another run, 3 a node, the hub or the bus lost, or the disk full, 130 SIGINT,
143 SIGTERM, 129 SIGHUP.
Prints a summary table (metrics with units, timing, pass/fail) and writes the paper-style
figures of the run (Figs. 3-7: i_d, i_q, speed, position, position error) into OUT unless
--no-plots.
Fault schedule (--fault, --faults FILE, [[scenario.faults]]): timing.json splits lost,
duplicate, out-of-order and corrupt frames into injected and unexplained (thresholds apply
to the unexplained ones) and reports each fault; a run ending in a latch caused by a
scheduled fault has ended_by = "fault_latch" and exits 0 when the reaction met its bound.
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
    for action in parser._actions:  # CONFIG is optional with --recover
        if action.dest == "config":
            action.nargs = "?"
            action.default = None
    parser.add_argument("--out", default=None, metavar="DIR",
                        help="output directory (required)")
    parser.add_argument("--recover", default=None, metavar="OUT",
                        help="assemble metrics, timing and trace of a run in OUT whose "
                        "`hil bench` process was killed, from the node files (ended_by "
                        "killed); no CONFIG needed")
    parser.add_argument("--mode", choices=[m.value for m in BenchMode], default=None,
                        help="override [timing] mode (default: the config's)")
    parser.add_argument("--time-scale", type=float, default=None, metavar="X",
                        help="override [timing] time_scale (real time: wall period = T x X)")
    add_rt_priority_argument(parser)
    add_log_options(parser)
    parser.add_argument("--dashboard", action="store_true",
                        help="show the live dashboard while it runs (q quits)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--no-plots", action="store_true",
                        help="do not write the paper-style figures (fig3_id.png ... "
                        "fig7_position_error.png) into --out")
    parser.add_argument("--watch-host", action="store_true",
                        help="real time: watch every CPU for host stalls (a SCHED_FIFO "
                        "watcher each, python -m hil.timing.stalls) and split the deadline "
                        "misses in timing.json (host_stalls) into the host's and the "
                        "bench's")
    add_bus_options(parser)
    parser.set_defaults(func=run)


METRIC_ROWS: tuple[tuple[str, str, str, str], ...] = (
    ("position_error_rms_rad", "position error RMS", "rad", ".3e"),
    ("position_error_max_rad", "position error max", "rad", ".3e"),
    ("speed_error_rms_rad_s", "speed error RMS", "rad/s", ".3f"),
    ("speed_error_max_rad_s", "speed error max", "rad/s", ".3f"),
    ("iq_ripple_a", "i_q ripple (0.10-0.15 s)", "A", ".3f"),
    ("id_rms_a", "i_d RMS", "A", ".3f"),
    ("current_peak_a", "|i_dq| peak", "A", ".1f"),
    ("switching_frequency_hz", "switching frequency", "Hz", ".0f"),
    ("load_torque_estimate_error_nm", "load estimate error", "N*m", ".4f"),
    ("firmware_step_median_us", "firmware step, median in the loop", "µs", ".2f"),
    ("loop_wall_s", "loop wall time (first to last step)", "s", ".3f"),
)


def metrics_table(metrics: dict[str, Any]) -> Table:
    """The run's metrics.json as a table with units (None shown as n/a)."""
    table = Table(title=f"{metrics['controller']}: {metrics['steps']} steps, "
                  f"{metrics['sim_time_s']:.3f} s simulated")
    table.add_column("metric")
    table.add_column("value", justify="right")
    table.add_column("unit")
    for key, label, unit, fmt in METRIC_ROWS:
        value = metrics.get(key)
        table.add_row(label, "n/a" if value is None else format(value, fmt), unit)
    frames = metrics.get("bus", {}).get("frames", {})
    if frames:
        table.caption = "frames on the bus: " + ", ".join(
            f"{name} {count}" for name, count in sorted(frames.items()))
    return table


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
        f"out of order {timing['frames_out_of_order']}, "
        f"error frames {timing.get('frames_error', 0)}: "
        + ("PASSED" if timing["passed"] else "FAILED: " + "; ".join(timing["violations"])))
    return table


def _child_args(args: argparse.Namespace, config: BenchConfig, out: Path) -> list[str]:
    """What each node process is told besides its bus: the effective config, validated here
    and serialised once (every override and the mode applied to it), and ``--arm``."""
    path = out / "nodes" / EFFECTIVE_CONFIG_FILE
    save_effective_config(config, path)
    return [EFFECTIVE_CONFIG_OPTION, str(path), *(["--arm"] if args.arm else [])]


def with_run_key(settings: BusSettings, config: BenchConfig) -> tuple[BusSettings, BenchConfig]:
    """Settings and config with the run's E2E key: ``per_run`` draws one here, once, in the
    parent (:func:`secrets.randbelow`: no seed or result depends on it); both nodes get it
    in their settings and effective config, the manifest records it."""
    key = secrets.randbelow(E2E_KEY_MAX + 1) if settings.e2e_key is None else settings.e2e_key
    settings = dataclasses.replace(settings, e2e_key=key)
    return settings, dataclasses.replace(
        config, bus=dataclasses.replace(config.bus, e2e_key=key))


def run(args: argparse.Namespace) -> int:
    """Execute ``hil bench``."""
    if args.recover is not None:
        return recover_killed(Path(args.recover))
    if args.config is None or args.out is None:
        raise ConfigError("hil bench: CONFIG and --out DIR are required (or --recover OUT)")
    config = load_config(args)
    warn_if_infeasible(config)
    mode = BenchMode(args.mode) if args.mode else config.timing.mode
    config = with_mode(config, mode)
    check_realtime_config(config, mode)
    if args.watch_host and mode is not BenchMode.REALTIME:
        raise ConfigError("--watch-host: host stalls only matter in real time "
                          "(--mode realtime)")
    config.faults.check_mode(FaultMode(mode.value))
    settings = bus_settings(config.bus, args, where=f"{args.config}: [bus]")
    refuse_in_process_bus(settings, "hil bench (plant and firmware)")
    settings, config = with_run_key(settings, config)
    # this process's one codec (the DBC loaded once), with the run's key
    codec = Codec(node_id=settings.node_id, e2e_key=e2e_key_of(settings))
    check_sensors_fit(config, codec)
    log_time = log_time_of(args, mode)  # checks --log's format, makes its folder
    check_output_file(args.log, "--log")
    with run_folder(args, config, "bench") as folder:
        return _run_in(folder, args, config, mode, settings, log_time, codec)


def _run_in(folder: RunFolder, args: argparse.Namespace, config: BenchConfig,  # noqa: PLR0917
            mode: BenchMode, settings: BusSettings, log_time: LogTime, codec: Codec) -> int:
    out = folder.out
    console = stderr_console()
    kwargs: dict[str, Any] = {"codec": codec}
    dashboard = None
    if args.dashboard:
        from hil.dashboard.app import LiveDashboard  # noqa: PLC0415
        from hil.link.bus import is_virtual  # noqa: PLC0415

        virtual = settings.interface == "auto" or is_virtual(settings.interface,
                                                              settings.channel)
        dashboard = LiveDashboard(
            codec, title=config.name,
            console=Console(stderr=True),  # `hil bench --dashboard > metrics.json` still draws
            bitrate=None if virtual else settings.bitrate, fd=settings.fd,
            data_bitrate=None if virtual else settings.data_bitrate,
            control_period=config.control_period,
            nominal_period=(config.control_period * config.timing.time_scale
                            if mode is BenchMode.REALTIME else None))
        kwargs |= {"on_message": dashboard.feed,
                   "should_stop": lambda: dashboard.quit_requested}
    watchers = StallWatchers(out / "host_stalls") if args.watch_host else None
    if watchers is not None:
        watchers.start()
    try:
        outcome = _run_nodes(args, config, mode, settings, log_time, out, console,
                             dashboard, kwargs)
    finally:
        watched = watchers.stop() if watchers is not None else False
    return _finish(folder, args, config, mode, outcome, console,
                   None if watchers is None else (watchers, watched), codec)


def _run_nodes(args: argparse.Namespace, config: BenchConfig,  # noqa: PLR0917
               mode: BenchMode, settings: BusSettings, log_time: LogTime, out: Path,
               console: Console, dashboard: Any, kwargs: dict[str, Any]) -> BenchOutcome:
    if dashboard is not None:
        with dashboard:
            outcome = run_bench(config, Path(args.config), out, settings,
                                child_args=_child_args(args, config, out), log_file=args.log,
                                log_time=log_time, armed=args.arm,
                                verbose=args.verbose > 0, **kwargs)
    else:
        with progress_bar(f"bench {config.name} ({mode.value})",
                          not args.no_progress) as progress:
            outcome = run_bench(config, Path(args.config), out, settings,
                                child_args=_child_args(args, config, out), log_file=args.log,
                                log_time=log_time, armed=args.arm,
                                progress=progress, verbose=args.verbose > 0,
                                on_started=lambda: console.print(
                                    f"bench: nodes running, {config.steps} steps"),
                                **kwargs)
    return outcome


def _finish(folder: RunFolder, args: argparse.Namespace, config: BenchConfig,  # noqa: PLR0917
            mode: BenchMode, outcome: BenchOutcome, console: Console,
            host: tuple[StallWatchers, bool] | None, codec: Codec) -> int:
    out = folder.out
    folder.release_reserve()
    ended_by = outcome.ended_by
    console.print(f"bus: {outcome.interface} {outcome.channel} ({outcome.transport_reason})")
    nodes = NodeTables.open(outcome.work)
    # docs/design/spec.md §5: the loop alone, as the plant timed it (first to last control step);
    # the
    # orchestrator's own span (children's start-up, logs) only if the plant did not say
    loop_wall_s = (nodes.plant_timing.loop_wall_s if nodes.plant_timing.loop_wall_s > 0.0
                   else outcome.loop_wall_s)
    # the drive's report and the reference the firmware executed, from its status file
    drive = nodes.firmware_status.get("drive") or {}
    profile = nodes.firmware_status.get("profile") or []
    metrics = table_metrics(config, nodes.rows, nodes.samples, nodes.record,
                            nodes.leg_transitions, loop_wall_s, profile=profile,
                            plant_intervals=nodes.plant_status.get("plant_intervals") or {})
    metrics["bus"] = bus_summary(outcome)
    metrics["mode"] = mode.value
    extra: list[str] = []
    if (mode is BenchMode.REALTIME and config.timing.max_tracking_ratio is not None
            and ended_by is EndReason.COMPLETED and metrics["steps"] == config.steps):
        metrics["offline_twin"], extra = _twin_check(config, metrics, out, codec)
    node_faults = node_fault_records(out) if config.faults else {}
    if outcome.babble is not None:
        node_faults["bench"] = outcome.babble
    injected = sum_injected(*node_faults.values())
    timing = timing_report(config, mode, nodes.plant_timing, FirmwareRecord(),
                           nodes.firmware_link, frames_per_id=dict(outcome.monitor.frames),
                           wall_s=loop_wall_s, extra_violations=extra,
                           columns=nodes.timing_column, injected=injected)
    watchdog = nodes.plant_timing.watchdog_tick
    section: list[dict[str, Any]] = []
    if config.faults:
        latch = run_latch(config, TableColumns(nodes.rows, lay.ROW_FIELDS), watchdog,
                          TableColumns(nodes.samples, SAMPLE_FIELDS))
        physical = {int(i): v
                    for i, v in node_faults.get("plant", {}).get("physical", {}).items()}
        section = fault_section(config.faults, node_faults, run_end_s=metrics["sim_time_s"],
                                physical=physical,
                                latch=latch, period_s=config.control_period,
                                missed_command=config.safety.missed_command.value)
        metrics["fault_schedule"] = config.faults.as_list()
        metrics["faults"] = section
        timing["faults"] = section
        if latch is not None and latch_caused_by_fault(section) and not outcome.interrupted:
            ended_by = EndReason.FAULT_LATCH
            # the latch is the reaction under test, not a failed timing check
            timing["violations"] = [v for v in timing["violations"]
                                    if not v.startswith("plant watchdog tripped")]
            timing["passed"] = not timing["violations"] and latch_met_bounds(section)
    timing["rt"] = read_reports(out / "nodes")
    mark_completion(timing, ended_by, metrics["steps"], config.steps)
    babbled = frozenset(e.target for e in config.faults.link if e.kind is FaultKind.BABBLE)
    _foreign_senders(timing, nodes.plant_status, nodes.firmware_status, babbled)
    timing["exit_codes"] = {"plant": outcome.plant_exit, "firmware": outcome.firmware_exit}
    scheduled: set[int] = set()
    if config.faults and mode is BenchMode.REALTIME:
        scheduled = scheduled_miss_ticks(config.faults, node_faults)
        timing["deadline_misses_by_faults"] = sum(
            1 for k in nodes.plant_timing.deadline_miss_ticks if k in scheduled)
    if host is not None:
        timing["host_stalls"] = _host_stalls(config, nodes, timing, *host,
                                             scheduled=scheduled)
    write_run_tables(out, config, metrics, nodes.rows, nodes.samples, nodes.record,
                     drive=drive)
    # the orchestrator's peak so far includes assembling trace.npz (the plots follow)
    timing["peak_rss_mib"] = {"bench": peak_rss_mib(),
                              "plant": nodes.plant_status.get("peak_rss_mib"),
                              "firmware": nodes.firmware_status.get("peak_rss_mib")}
    write_json(out / "timing.json", timing)
    folder.manifest.finish(ended_by, metrics["steps"], messages=outcome.messages)
    steps = metrics["steps"]
    figures: list[Path] = []
    if not args.no_plots and steps > 0:
        from hil.report.plots import plot_comparison, run_series  # noqa: PLC0415 (matplotlib)

        figures = plot_comparison([run_series(config, _plot_samples(nodes.samples))], out)
    stdout = Console()
    stdout.print(metrics_table(metrics))
    stdout.print(summary_table(timing))
    host = timing.get("host_stalls")
    if host is not None:
        stdout.print(
            f"host stalls on CPUs {host['cpus']}: {host['stalls']} "
            f"({host['stolen_s']:.3f} s, longest {host['longest_ms']:.1f} ms); deadline "
            f"misses {host['deadline_misses_by_host']} by host stalls, "
            f"{host['deadline_misses_unexplained']} unexplained"
            if host["watched"] else "host stalls: not watched (no SCHED_FIFO here)")
    for line in refusal_lines(timing.get("rt", {})):
        stdout.print(line, soft_wrap=True)
    stdout.print(f"timing checks: {'PASS' if timing['passed'] else 'FAIL'}"
                 + ("" if timing["passed"] else " (" + "; ".join(timing["violations"]) + ")"))
    stdout.print(f"wrote {out}/metrics.json, timing.json, trace.npz, samples.npz"
                 + (f" and {len(figures)} figures" if figures else ""))
    if outcome.interrupted:
        report_ending(f"interrupted after {steps} steps ({ended_by.value}); outputs written "
                      f"to {out}")
        return exit_code(ended_by)
    if ended_by in (EndReason.PEER_LOST, EndReason.TRANSPORT_ERROR, EndReason.DISK_FULL,
                    EndReason.KILLED):
        detail = "; ".join(m.splitlines()[0] for m in outcome.messages) or ended_by.value
        report_ending(f"error: run ended by {ended_by.value} after {steps} steps ({detail}); "
                      f"outputs of the steps completed written to {out}")
        logger.debug("node messages:\n%s", "\n".join(outcome.messages))
        return exit_code(ended_by)
    if ended_by is EndReason.FAULT_LATCH:
        violations = timing["violations"]
        if violations:
            report_ending("error: timing check failed: " + "; ".join(violations))
            return 1
        return fault_latch_exit(section, round(section_latch_s(section) / config.control_period))
    if watchdog >= 0 or not timing["passed"]:
        report_ending("error: timing check failed: " + "; ".join(timing["violations"]))
        return 1
    return 0


def _foreign_senders(timing: dict[str, Any], plant: dict[str, Any],
                     firmware: dict[str, Any], babbled: frozenset[str] = frozenset()) -> None:
    """timing.json's ``second_sender`` (frames on a node's own ids, per name) and
    ``ended_by_detail`` (a STOP that came on a stream another sender used).

    Frames of a message the fault schedule babbles (``babble`` with that ``target``) are the
    schedule's second sender: counted, not a violation."""
    second = {"plant": dict(plant.get("second_sender") or {}),
              "firmware": dict(firmware.get("second_sender") or {})}
    timing["second_sender"] = second
    for node, counts in second.items():
        names = {n: c for n, c in counts.items() if n not in babbled}
        if names:
            listed = ", ".join(f"{n} x{c}" for n, c in sorted(names.items()))
            line = f"a second sender on the {node}'s identifiers: {listed}"
            logger.warning("%s", line)
            timing["passed"] = False
            timing.setdefault("violations", []).append(line)
    detail = firmware.get("stopped_by_detail")
    if detail:
        timing["ended_by_detail"] = detail
        logger.warning("%s", detail)


def recover_killed(out: Path) -> int:
    """``hil bench --recover OUT``: the outputs of a run whose bench process was killed
    (exit 3: the run did not complete; ConfigError when ``out`` holds no such run)."""
    from hil.cli.main import build_parser  # noqa: PLC0415  (main imports this module)

    manifest = killed_run(out)
    if manifest is None:
        raise ConfigError(f"--recover {out}: no killed `hil bench` run there (a run folder "
                          "whose manifest.json has no ending, with its nodes/ files)")
    args = build_parser().parse_args(["bench", *recorded_argv(manifest)])
    config = load_config(args)
    mode = BenchMode(args.mode) if args.mode else config.timing.mode
    codec = Codec(node_id=config.bus.node_id, e2e_key=int(manifest.get("e2e_key") or 0))
    lock = OutDirLock(out)
    lock.acquire()  # refused while the run is alive; a dead owner's lock is taken over
    try:
        folder = RunFolder(out, lock, Manifest(out, config, command="bench"))
        folder.manifest.data = manifest
        folder.release_reserve()
        outcome = BenchOutcome(
            interface="-", channel="-", transport_reason="recovered: the bench was killed",
            work=out / "nodes", monitor=FrameReceiver(codec).stats, loop_wall_s=0.0,
            plant_exit=None, firmware_exit=None, ended_by=EndReason.KILLED,
            messages=["the `hil bench` process was killed; outputs assembled from the node "
                      "files by `hil bench --recover`"])
        args.no_plots = True
        return _finish(folder, args, config, mode, outcome, stderr_console(), None, codec)
    finally:
        lock.release()


PLOT_POINTS = 200_000
"""At most this many 5 µs samples go into the figures (longer runs are decimated)."""


def _host_stalls(config: BenchConfig, nodes: NodeTables, timing: dict[str, Any],
                 watchers: StallWatchers, watched: bool, *,
                 scheduled: set[int]) -> dict[str, Any]:
    """timing.json's ``host_stalls``: what the watchers saw and which deadline misses it
    explains (:func:`hil.timing.stalls.explain_misses`; the misses at ``scheduled`` ticks
    are the fault schedule's)."""
    for message in watchers.messages:
        logger.warning("%s", message)
    stalls = watchers.stalls() if watched else []
    explained = None
    if watched:
        p50 = timing["latency_us"]["p50"]
        explained = explain_misses(
            nodes.plant_timing.deadline_miss_ticks,
            CellColumn(FileTable(nodes.work / "plant_tick.f64", 1)),
            CellColumn(FileTable(nodes.work / "plant_late_us.f64", 1), scale=1e-6),
            merged(stalls), wall_period_s=config.control_period * config.timing.time_scale,
            latency_p50_s=0.0 if p50 is None else p50 / 1e6, scheduled=scheduled)
    return host_report(stalls, explained, cpus=watchers.cpus, watched=watched)


def _plot_samples(samples: RecordTable) -> SimpleNamespace:
    """The true-state samples as plotting columns, decimated to :data:`PLOT_POINTS`
    (read block by block: memory does not grow with the run)."""
    stride = max(1, -(-samples.rows // PLOT_POINTS))
    blocks = [samples.read(start, min(samples.rows, start + 65536))[::stride]
              for start in range(0, samples.rows, 65536 - 65536 % stride)]
    table = np.vstack(blocks) if blocks else np.empty((0, len(SAMPLE_FIELDS)))
    return SimpleNamespace(**{name: table[:, i] for i, name in enumerate(SAMPLE_FIELDS)})


def _twin_check(config: BenchConfig, metrics: dict[str, Any], out: Path,
                codec: Codec) -> tuple[dict[str, Any], list[str]]:
    """The offline twin's tracking figures (streamed through a scratch folder)."""
    work = out / ".twin"
    sink = FileSink(work)
    try:
        twin = simulate(config, sink=sink, codec=codec)
        sink.close()
        rows, samples, record = sink.tables()
        twin_metrics = table_metrics(config, rows, samples, record, sink.leg_transitions,
                                     twin.loop_wall_s, profile=twin.profile)
    finally:
        sink.close()
        shutil.rmtree(work, ignore_errors=True)
    summary = {k: twin_metrics[k] for k in (
        "position_error_rms_rad", "speed_error_rms_rad_s", "position_error_max_rad")}
    return summary, tracking_violations(metrics, twin_metrics, config.timing.max_tracking_ratio
                                        or 0.0)
