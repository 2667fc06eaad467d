"""``hil plant``: the plant emulator process alone (to face real firmware or `hil firmware`)."""

from __future__ import annotations

import argparse
import logging
import sys

from hil.cli.common import positive_seconds
from hil.cli.node_setup import (
    add_bus_options,
    add_node_arguments,
    print_summary,
    run_node_lifecycle,
    setup_node,
)
from hil.config import BenchMode
from hil.ending import EndReason, exit_code
from hil.runtime.plant_node import PlantNode
from hil.runtime.rt import write_report
from hil.store.files import write_json

logger = logging.getLogger(__name__)

EPILOG = """\
examples:
  hil hub --port 47000 &
  hil plant bench_configs/paper_mpc_position_designed.toml -i remote -c ws://127.0.0.1:47000/ \\
      --out runs/plant
  hil plant bench_configs/paper_foc.toml -i socketcan -c vcan0 --out runs/plant
  hil plant bench_configs/paper_foc.toml -i pcan -c PCAN_USBBUS1 -b 1000000 --arm --out runs/p

waits for the firmware's heartbeat, runs the scenario in lockstep (one control period per
command frame), sends BenchControl STOP. Streams its records into OUT while it runs
(plant_rows.f64, plant_samples.f64, plant_*.f64 timing samples, plant_status.json) and
writes OUT/plant_bus.json (what the opened bus reports) and, with a fault schedule,
OUT/plant_faults.json; --log records every frame it sends and receives.
"""


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil plant``."""
    parser = subparsers.add_parser(
        "plant", help="run the plant emulator process on a bus",
        description="The plant emulator (PMSM, inverter, sensors, load) as a CAN node.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_node_arguments(parser, out_help="where the plant streams its records",
                       mode_help="override [timing] mode (lockstep or realtime)")
    parser.add_argument("--peer-timeout", type=positive_seconds, default=30.0, metavar="S",
                        help="seconds to wait for the firmware heartbeat (default: %(default)s)")
    parser.add_argument("--command-timeout", type=positive_seconds, default=5.0, metavar="S",
                        help="lockstep watchdog: seconds without the awaited command "
                        "(default: %(default)s)")
    parser.add_argument("--no-sequencer", action="store_true",
                        help="do not send the scenario's moves and drive commands (another "
                        "motion controller, e.g. `hil move` or a PLC, commands the drive)")
    add_bus_options(parser)
    parser.set_defaults(func=run, fast_exit=True)


def run(args: argparse.Namespace) -> int:
    """Execute ``hil plant``."""
    node_setup = setup_node(args, "measurements (the plant would answer a real controller)",
                            role="plant")
    config, out, bus = node_setup.config, node_setup.out, node_setup.bus
    realtime = node_setup.mode is BenchMode.REALTIME
    try:
        node = PlantNode(config, bus, node_setup.codec, realtime=realtime,
                         peer_timeout=args.peer_timeout, command_timeout=args.command_timeout,
                         out=out, sequencer=not args.no_sequencer)
    except BaseException:
        node_setup.close()
        raise
    node_setup.attach(node.link)

    def body() -> None:
        node.wait_for_firmware()
        if realtime:
            node.run_realtime(config.steps)
        else:
            node.run_lockstep(config.steps)

    def close() -> None:
        try:
            assert node.stream is not None
            node.stream.close()
            if node.rt_report is not None:
                write_report(out, "plant", node.rt_report)
            if config.faults:
                write_json(out / "plant_faults.json", node.faults_json())
        finally:
            node_setup.close()

    reason, error = run_node_lifecycle("plant", body, node.flush, close, bus, debug=args.debug)
    t = node.timing
    ended = reason.value if error is None else f"{reason.value} ({error})"
    if reason is EndReason.COMPLETED and t.watchdog_tick >= 0:
        ended = f"watchdog at tick {t.watchdog_tick}"
    print_summary("plant", steps=node.steps_done, link=node.link, ended=ended,
                  recording=node_setup.recording)
    logger.info("plant: %d steps, %d deadline misses, watchdog tick %d (%s)", node.steps_done,
                t.deadline_misses, t.watchdog_tick, reason.value)
    if error is None and reason is EndReason.COMPLETED and t.watchdog_tick >= 0:
        print(f"error: watchdog tripped at tick {t.watchdog_tick}: no command for "
              f"{config.timing.watchdog_ticks} ticks; plant in safe state", file=sys.stderr)
        return 1
    return exit_code(reason)
