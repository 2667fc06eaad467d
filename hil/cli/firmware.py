"""``hil firmware``: the firmware-model process alone (to face a real drive or `hil plant`)."""

from __future__ import annotations

import argparse
import logging

from hil.cli.common import positive_seconds
from hil.cli.node_setup import (
    add_bus_options,
    add_node_arguments,
    print_summary,
    run_node_lifecycle,
    setup_node,
)
from hil.config import BenchMode
from hil.ending import exit_code
from hil.runtime.firmware_node import FirmwareNode
from hil.runtime.rt import GcPause, apply_rt, node_settings, write_report
from hil.store.files import write_json

logger = logging.getLogger(__name__)

EPILOG = """\
examples:
  hil firmware bench_configs/paper_mpc_position_designed.toml -i remote \\
      -c ws://127.0.0.1:47000/ --out runs/fw
  hil firmware bench_configs/paper_foc.toml -i socketcan -c vcan0 --out runs/fw
  hil firmware bench_configs/paper_foc.toml -i kvaser -c 0 -b 1000000 --arm --out runs/fw

answers every Measurement frame with one command frame until BenchControl STOP; streams its
own log (references, estimates, cost, step times) into OUT/firmware_record.f64 and
OUT/firmware_status.json while it runs, and writes OUT/firmware_bus.json (what the opened
bus reports) and, with a fault schedule, OUT/firmware_faults.json; --log records every
frame it sends and receives.
"""


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil firmware``."""
    parser = subparsers.add_parser(
        "firmware", help="run the firmware-model process on a bus",
        description="The firmware model (EKF + FCS-MPC or FOC) as a CAN node.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_node_arguments(parser, out_help="where the firmware streams its record",
                       mode_help="override [timing] mode (the firmware only reacts to "
                       "measurements; real time requires actuation_delay_steps = 1)")
    parser.add_argument("--peer-timeout", type=positive_seconds, default=60.0, metavar="S",
                        help="seconds to wait for the first measurement (default: %(default)s)")
    parser.add_argument("--measurement-timeout", type=positive_seconds, default=5.0, metavar="S",
                        help="watchdog once running (default: %(default)s)")
    add_bus_options(parser)
    parser.set_defaults(func=run, fast_exit=True)


def run(args: argparse.Namespace) -> int:
    """Execute ``hil firmware``."""
    node_setup = setup_node(args, "gate vectors (they would switch a real inverter)",
                            role="firmware")
    out, bus = node_setup.out, node_setup.bus
    try:
        node = FirmwareNode(node_setup.config, bus, node_setup.codec,
                            peer_timeout=args.peer_timeout,
                            measurement_timeout=args.measurement_timeout, out=out,
                            realtime=node_setup.mode is BenchMode.REALTIME)
    except BaseException:
        node_setup.close()
        raise
    node_setup.attach(node.link)
    realtime = node_setup.mode is BenchMode.REALTIME
    gc_pause = GcPause(realtime)
    if realtime:
        write_report(out, "firmware", apply_rt(node_settings(node_setup.config.timing,
                                                              "firmware")))

    def body() -> None:
        gc_pause.start()
        try:
            node.run()
        finally:
            gc_pause.stop()

    def close() -> None:
        try:
            node.close()
            if node_setup.config.faults:
                write_json(out / "firmware_faults.json", node.faults_json())
        finally:
            node_setup.close()

    reason, error = run_node_lifecycle("firmware", body, node.flush, close, bus,
                                       debug=args.debug)
    ended = f"stopped by {node.stopped_by or '-'}" if error is None else (
        f"{reason.value} ({error})")
    print_summary("firmware", steps=node.steps, link=node.link, ended=ended,
                  recording=node_setup.recording)
    logger.info("firmware: %d steps, stopped by %s (%s)", node.steps, node.stopped_by or "-",
                reason.value)
    return exit_code(reason)
