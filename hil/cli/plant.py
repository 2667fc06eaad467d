"""``hil plant``: the plant emulator process alone (to face real firmware or `hil firmware`)."""

from __future__ import annotations

import argparse
import logging
import sys

from hil.cli.busargs import (
    add_bus_options,
    bus_settings,
    check_armed,
    extra_bus_kwargs,
    open_settings_bus,
    require_standalone_bus,
)
from hil.cli.common import (
    add_config_argument,
    check_realtime_config,
    ignore_further_interrupts,
    load_config,
)
from hil.cli.main import EXIT_INTERRUPTED
from hil.config import BenchMode
from hil.link.codec import Codec
from hil.report.outputs import prepare_out_dir
from hil.runtime.plant_node import PlantNode
from hil.runtime.records import save_plant_log, save_plant_timing

logger = logging.getLogger(__name__)

EPILOG = """\
examples:
  hil hub --port 47000 &
  hil plant bench_configs/paper_mpc_position_designed.toml -i remote -c ws://127.0.0.1:47000/ \\
      --out runs/plant
  hil plant bench_configs/paper_foc.toml -i socketcan -c vcan0 --out runs/plant
  hil plant bench_configs/paper_foc.toml -i pcan -c PCAN_USBBUS1 -b 1000000 --arm --out runs/p

waits for the firmware's heartbeat, runs the scenario in lockstep (one control period per
command frame), sends BenchControl STOP, and writes OUT/plant_log.npz.
"""


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil plant``."""
    parser = subparsers.add_parser(
        "plant", help="run the plant emulator process on a bus",
        description="The plant emulator (PMSM, inverter, sensors, load) as a CAN node.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_config_argument(parser)
    parser.add_argument("--out", required=True, metavar="DIR", help="where plant_log.npz goes")
    parser.add_argument("--peer-timeout", type=float, default=30.0, metavar="S",
                        help="seconds to wait for the firmware heartbeat (default: %(default)s)")
    parser.add_argument("--command-timeout", type=float, default=5.0, metavar="S",
                        help="watchdog: seconds without the awaited command (default: "
                        "%(default)s)")
    parser.add_argument("--time-scale", type=float, default=None, metavar="X",
                        help="override [timing] time_scale")
    parser.add_argument("--mode", choices=[m.value for m in BenchMode], default=None,
                        help="override [timing] mode (lockstep or realtime)")
    add_bus_options(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Execute ``hil plant``."""
    config = load_config(args)
    mode = BenchMode(args.mode) if args.mode else config.timing.mode
    check_realtime_config(config, mode)
    settings = require_standalone_bus(bus_settings(config.bus, args))
    check_armed(settings, args.arm, "measurements (the plant would answer a real controller)")
    out = prepare_out_dir(args.out)
    codec = Codec(node_id=settings.node_id)
    bus = open_settings_bus(settings, **extra_bus_kwargs(args))
    realtime = mode is BenchMode.REALTIME
    node = PlantNode(config, bus, codec, realtime=realtime, peer_timeout=args.peer_timeout,
                     command_timeout=args.command_timeout)
    code = 0
    try:
        node.wait_for_firmware()
        if realtime:
            node.run_realtime(config.steps)
        else:
            node.run_lockstep(config.steps)
    except KeyboardInterrupt:
        ignore_further_interrupts()
        code = EXIT_INTERRUPTED
    finally:
        save_plant_log(out / "plant_log.npz", node.emulator.log, node.emulator.plant.samples)
        save_plant_timing(out / "plant_timing.npz", node.timing)
        bus.shutdown()
    t = node.timing
    logger.info("plant: %d steps, %d deadline misses, watchdog tick %d", node.steps_done,
                t.deadline_misses, t.watchdog_tick)
    if code == 0 and t.watchdog_tick >= 0:
        print(f"error: watchdog tripped at tick {t.watchdog_tick}: no command for "
              f"{config.timing.watchdog_ticks} ticks; plant in safe state", file=sys.stderr)
        return 1
    return code
