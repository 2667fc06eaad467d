"""``hil firmware``: the firmware-model process alone (to face a real drive or `hil plant`)."""

from __future__ import annotations

import argparse
import logging

from hil.cli.common import ignore_further_interrupts
from hil.cli.main import EXIT_INTERRUPTED
from hil.cli.node_setup import (
    add_bus_options,
    add_node_arguments,
    print_summary,
    setup_node,
)
from hil.config import BenchMode
from hil.report.outputs import write_json
from hil.runtime.firmware_node import FirmwareNode
from hil.runtime.records import save_firmware_record, save_link_counters
from hil.runtime.rt import GcPause, apply_rt, node_settings, write_report

logger = logging.getLogger(__name__)

EPILOG = """\
examples:
  hil firmware bench_configs/paper_mpc_position_designed.toml -i remote \\
      -c ws://127.0.0.1:47000/ --out runs/fw
  hil firmware bench_configs/paper_foc.toml -i socketcan -c vcan0 --out runs/fw
  hil firmware bench_configs/paper_foc.toml -i kvaser -c 0 -b 1000000 --arm --out runs/fw

answers every Measurement frame with one command frame until BenchControl STOP, then writes
OUT/firmware_record.npz (its own log: references, estimates, cost, step times) and
OUT/firmware_bus.json (what the opened bus reports); --log records every frame it sends and
receives.
"""


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil firmware``."""
    parser = subparsers.add_parser(
        "firmware", help="run the firmware-model process on a bus",
        description="The firmware model (EKF + FCS-MPC or FOC) as a CAN node.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_node_arguments(parser, out_help="where firmware_record.npz goes",
                       mode_help="override [timing] mode (the firmware only reacts to "
                       "measurements; real time requires actuation_delay_steps = 1)")
    parser.add_argument("--peer-timeout", type=float, default=60.0, metavar="S",
                        help="seconds to wait for the first measurement (default: %(default)s)")
    parser.add_argument("--measurement-timeout", type=float, default=5.0, metavar="S",
                        help="watchdog once running (default: %(default)s)")
    add_bus_options(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Execute ``hil firmware``."""
    node_setup = setup_node(args, "gate vectors (they would switch a real inverter)",
                            role="firmware")
    out, bus = node_setup.out, node_setup.bus
    try:
        node = FirmwareNode(node_setup.config, bus, node_setup.codec,
                            peer_timeout=args.peer_timeout,
                            measurement_timeout=args.measurement_timeout)
    except BaseException:
        node_setup.close()
        raise
    node_setup.attach(node.link)
    code = 0
    realtime = node_setup.mode is BenchMode.REALTIME
    gc_pause = GcPause(realtime)
    ended = "completed"
    try:
        if realtime:
            write_report(out, "firmware", apply_rt(node_settings(node_setup.config.timing,
                                                                  "firmware")))
        gc_pause.start()
        node.run()
    except KeyboardInterrupt:
        ignore_further_interrupts()
        code = EXIT_INTERRUPTED
        ended = "interrupted"
    except BaseException as exc:
        ended = f"error ({type(exc).__name__})"
        raise
    finally:
        gc_pause.stop()
        try:
            node.finish_record()
            save_firmware_record(out / "firmware_record.npz", node.record)
            save_link_counters(out / "firmware_link.npz", node.counters,
                               node.dropped_on_purpose)
            if node_setup.config.faults:
                write_json(out / "firmware_faults.json", node.faults_json())
        finally:
            node_setup.close()
            if ended == "completed":
                ended = f"stopped by {node.stopped_by or '-'}"
            print_summary("firmware", steps=len(node.record), link=node.link, ended=ended,
                          recording=node_setup.recording)
    logger.info("firmware: %d steps, stopped by %s", len(node.record), node.stopped_by or "-")
    return code
