"""``hil drive``: the bench's plant and firmware as one CANopen CiA 402 servo drive on a bus."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hil.cli.busargs import (
    add_bus_options,
    bus_settings,
    open_armed_bus,
    refuse_in_process_bus,
    require_standalone_bus,
)
from hil.cli.common import add_config_argument, load_config
from hil.ending import exit_code, interrupt_reason
from hil.errors import ConfigError

if TYPE_CHECKING:
    from hil.canopen.device import VirtualDrive

INPUTS_FILE = "canopen_inputs.json"
"""What the drive received per SYNC (the replay's input)."""

EPILOG = """\
examples:
  hil hub --port 47000 &
  BUS="-i remote -c ws://127.0.0.1:47000/"
  hil drive bench_configs/paper_mpc_position_designed.toml --node-id 5 $BUS --out runs/d5
  hil drive CONFIG --node-id 5 $BUS --sync-clock --duration 3 --out runs/d5
  hil drive CONFIG --replay runs/d5 --out runs/d5-again
  hil move --protocol canopen --node-id 5 $BUS --position 6.283 --omega-max 60 --alpha 3000

The EDS to import into a master is dbc/hil_drive.eds.
exit codes: 0 ended by --duration, 2 bad usage or an unarmed physical bus, 3 bus failure,
130/143 ended by SIGINT/SIGTERM (outputs written).
"""


def _node_id(text: str) -> int:
    try:
        value = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a node id, got {text!r}") from None
    if not 1 <= value <= 127:
        raise argparse.ArgumentTypeError(f"CANopen node ids are 1..127, got {value}")
    return value


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil drive``."""
    parser = subparsers.add_parser(
        "drive", help="run a virtual CiA 402 servo drive (CANopen) on a bus",
        description="The config's motor, inverter, sensors, controller, safety, load and "
        "faults as one CANopen CiA 402 node (dbc/hil_drive.eds): a master commands the "
        "motion; the scenario's moves and duration are ignored.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_argument(parser)
    parser.add_argument("--sync-clock", action="store_true",
                        help="advance the physics one communication cycle (0x1006) per SYNC "
                        "received and never otherwise: a deterministic, replayable run")
    parser.add_argument("--replay", type=Path, default=None, metavar="RUN_DIR",
                        help="no bus: feed a --sync-clock run's received set-points back "
                        "(its canopen_inputs.json) and write the same trace")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="run folder: plant and firmware tables, drive.json, canopen.json")
    add_bus_options(parser)
    for action in parser._actions:
        if action.dest == "node_id":
            action.type = _node_id
            action.help = "CANopen node id 1..127 (required unless --replay)"
    parser.set_defaults(func=run)


def _sink(out: Path | None) -> Any:
    if out is None:
        return None
    from hil.runtime.offline import FileSink  # noqa: PLC0415

    return FileSink(out)


def _write(out: Path | None, drive: VirtualDrive, sink: Any, config_path: str) -> None:
    if out is None:
        return
    from hil.runtime.sequencer import drive_report  # noqa: PLC0415

    sink.close()
    (out / "drive.json").write_text(json.dumps(drive_report(drive.axis.drive), indent=1))
    (out / "canopen.json").write_text(json.dumps(drive.report(), indent=1))
    (out / INPUTS_FILE).write_text(json.dumps({
        "config": config_path, "node_id": drive.node_id, "sync_clock": drive.sync_clock,
        "inputs": drive.inputs}))


def run(args: argparse.Namespace) -> int:
    """Execute ``hil drive``."""
    from hil.canopen.device import VirtualDrive  # noqa: PLC0415

    node_id = args.node_id
    args.node_id = None  # the bench's axis id (0..63) is not the CANopen node id
    config = load_config(args)
    if args.replay is not None:
        try:
            record = json.loads((args.replay / INPUTS_FILE).read_text())
        except (OSError, ValueError) as exc:
            raise ConfigError(f"--replay {args.replay}: no readable {INPUTS_FILE}: {exc}") \
                from None
        if not record.get("sync_clock"):
            raise ConfigError(f"--replay {args.replay}: that run had no --sync-clock: its "
                              "physics followed the wall clock and cannot be replayed")
        sink = _sink(args.out)
        drive = VirtualDrive(config, int(record["node_id"]), None, sync_clock=True, sink=sink)
        drive.replay(record["inputs"])
        _write(args.out, drive, sink, args.config)
        print(f"replayed {drive.syncs} SYNCs, {drive.axis.k} control steps")
        return 0
    if node_id is None:
        raise ConfigError("--node-id N (1..127) is required")
    settings = bus_settings(config.bus, args, where=f"{args.config}: [bus]")
    refuse_in_process_bus(settings, "hil drive (its master is another process)")
    settings = require_standalone_bus(settings)
    bus = open_armed_bus(settings, armed=args.arm,
                         what="a CiA 402 drive's frames (a master acts on its TPDOs)")
    sink = _sink(args.out)
    drive = VirtualDrive(config, node_id, bus, sync_clock=args.sync_clock, sink=sink)
    code = 0
    try:
        drive.start()
        print(f"hil drive: node {node_id} on {bus.channel_info}, "
              f"{'SYNC clock' if args.sync_clock else 'real time'}", flush=True)
        while args.duration is None or drive.axis.t < args.duration:
            time.sleep(0.02)
            failure = drive.network.notifier.exception if drive.network and \
                drive.network.notifier else None
            if failure is not None:
                from hil.errors import TransportError  # noqa: PLC0415

                raise TransportError(f"bus failure: {failure}")
    except KeyboardInterrupt as exc:
        code = exit_code(interrupt_reason(exc))
    finally:
        drive.close()
        with drive.lock:
            _write(args.out, drive, sink, args.config)
        try:
            bus.shutdown()
        except OSError as exc:  # the peer (a hub) went first: nothing is lost
            logging.getLogger(__name__).info("bus shutdown: %s", exc)
    print(f"hil drive: {drive.state.name}, {drive.syncs} SYNCs, {drive.axis.k} steps",
          file=sys.stderr)
    return code
