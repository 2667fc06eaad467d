"""``hil replay``: a recording through the firmware model (exact check), or onto a bus."""

from __future__ import annotations

import argparse
import sys

from hil.cli.busargs import (
    add_bus_options,
    bus_settings,
    open_armed_bus,
    refuse_in_process_bus,
    require_standalone_bus,
)
from hil.cli.common import ignore_further_interrupts
from hil.cli.main import EXIT_INTERRUPTED
from hil.config import BenchConfig, e2e_key_of
from hil.errors import ConfigError
from hil.link.codec import Codec
from hil.runtime.manifest import recording_e2e_key
from hil.runtime.replay import play_to_bus, read_recording, replay

EPILOG = """\
examples:
  hil bench bench_configs/paper_mpc_position_designed.toml --out runs/b --log runs/b/bus.asc
  hil replay bench_configs/paper_mpc_position_designed.toml runs/b/bus.asc
  hil replay bench_configs/paper_foc.toml runs/foc/bus.log --node-id 2
  hil replay bench_configs/paper_mpc_position_designed.toml runs/b/bus.asc --to-bus \\
      -i remote -c ws://127.0.0.1:47000/

Without --to-bus: feeds the recorded Measurement and BenchControl frames (E2E and sequence
checked, as the firmware node does, with the run's E2E key: the e2e_key of the manifest.json
next to RECORDING, or --e2e-key K) to the firmware model of CONFIG and checks that it
produces exactly the recorded GateCommand vectors / PwmCommand duty codes. Exit 0 on an
exact match; 1 at the first divergence, printed with its step, simulated time, counter,
recorded frame, expected and produced vector and the model's cost of both; 2 for an
unreadable recording or config, or one whose frames all fail their E2E check (wrong key).

With --to-bus: sends every recorded frame onto the bus (CONFIG's [bus], overridden by the
bus options) at its recorded timing. A non-virtual bus needs --arm.
Recordings: any python-can log format by extension (.asc .blf .csv .db .log .mf4 .trc).
"""

_BUS_FLAGS = ("interface", "channel", "bitrate", "data_bitrate", "bus_kwargs", "timing",
              "use_python_can_config")


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil replay``."""
    parser = subparsers.add_parser(
        "replay", help="check a recording against the firmware model, or play it onto a bus",
        description="Replay a bus recording through the firmware model and check it decides "
        "exactly as recorded; or play it onto a bus at its recorded timing (--to-bus).",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("config", metavar="CONFIG", help="bench config TOML of the firmware")
    parser.add_argument("recording", metavar="RECORDING", help="recording (hil bench --log)")
    parser.add_argument("--to-bus", action="store_true",
                        help="play the recording onto the bus instead of checking it")
    add_bus_options(parser)
    parser.set_defaults(func=run)


def _bus_options_given(args: argparse.Namespace) -> bool:
    return any(getattr(args, name, None) for name in _BUS_FLAGS) or bool(
        getattr(args, "fd", False) or getattr(args, "arm", False))


def run(args: argparse.Namespace) -> int:
    """Execute ``hil replay``."""
    config = BenchConfig.from_toml(args.config)
    settings = bus_settings(config.bus, args)
    if args.to_bus:
        return _to_bus(args, config)
    if _bus_options_given(args):
        raise ConfigError("bus options (-i/-c/-b/--fd/--arm ...) only apply with --to-bus")
    key = recording_e2e_key(args.recording, getattr(args, "e2e_key", None),
                            default=e2e_key_of(settings))
    codec = Codec(node_id=settings.node_id, e2e_key=key)
    result = replay(config, read_recording(args.recording), codec, source=args.recording)
    if result.divergence is not None:
        print(f"replay: divergence at {result.divergence.describe()}", file=sys.stderr)
        print(f"replay: {result.compared} commands matched before it", file=sys.stderr)
        return 1
    if result.compared == 0:
        print(f"replay: no command frame of node {settings.node_id} in {args.recording} "
              "answered a measurement the model handled", file=sys.stderr)
        return 1
    if result.unmatched:
        print(f"replay: {result.unmatched} command frames answered no measurement the model "
              "handled (echo counter not the latest measurement)", file=sys.stderr)
        return 1
    print(f"replay: exact, {result.compared} commands reproduced over {result.measurements} "
          f"measurements ({result.missing} without a recorded command"
          f"{', stopped by ' + result.stopped_by if result.stopped_by else ''})")
    return 0


def _to_bus(args: argparse.Namespace, config: BenchConfig) -> int:
    settings = bus_settings(config.bus, args, where=f"{args.config}: [bus]")
    refuse_in_process_bus(settings, "hil replay --to-bus (its listeners are other processes)")
    settings = require_standalone_bus(settings)
    frames = read_recording(args.recording)
    # the one interlock of every sender (by what the bus is, before the first frame)
    bus = open_armed_bus(settings, armed=args.arm, what="recorded measurements and gate "
                         "vectors (they would drive real hardware)")
    sent = 0

    def count(n: int) -> None:
        nonlocal sent
        sent = n

    code = 0
    try:
        play_to_bus(frames, bus, fd=settings.fd, on_sent=count)
    except KeyboardInterrupt:
        ignore_further_interrupts()
        code = EXIT_INTERRUPTED
    finally:
        bus.shutdown()
    print(f"replay: sent {sent} frames to {settings.interface} {settings.channel or ''}"
          f"{' (interrupted)' if code else ''}")
    return code
