"""``hil shadow``: a passive conformance node judging a firmware under test, per decision."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from hil.cli.busargs import (
    add_bus_options,
    bus_settings,
    open_settings_bus,
    require_standalone_bus,
)
from hil.cli.common import ignore_further_interrupts
from hil.cli.main import EXIT_INTERRUPTED
from hil.config import BenchConfig, e2e_key_of
from hil.errors import BenchError, ConfigError
from hil.link.codec import Codec
from hil.runtime.manifest import check_e2e_key_fits, recording_e2e_key
from hil.runtime.replay import read_recording
from hil.runtime.shadow import DEFAULT_TIE_THRESHOLD, Shadow, shadow_bus, shadow_recording
from hil.store.files import prepare_out_dir, write_json

EPILOG = """\
examples:
  hil hub --port 47000 &
  hil shadow bench_configs/paper_mpc_position_designed.toml -i remote \\
      -c ws://127.0.0.1:47000/ --out runs/shadow        # then start the firmware under test
  hil shadow bench_configs/paper_mpc_position_designed.toml -i socketcan -c can0 --out runs/s
  hil shadow bench_configs/paper_mpc_position_designed.toml runs/b/bus.asc --out runs/s \\
      --min-agreement 0.99

Live (no RECORDING): listens on CONFIG's [bus] (overridden by the bus options) and never
sends, so it needs no --arm. A `hil bench` run protects its frames with a key drawn per run:
give it as --e2e-key K (its manifest.json's e2e_key); per_run means 0 here. Over a RECORDING
the key is the e2e_key of the manifest.json next to it (--out OUT --log OUT/bus.asc), unless
--e2e-key is given; all frames failing their E2E check is exit 2 (wrong key).
For every Measurement the firmware model of CONFIG decides; the
GateCommand the firmware under test sent for it (matched by the echoed counter) is compared
with that decision, and the model's observer is fed the vector the firmware under test
applied (one disagreement does not cascade). Two different vectors whose costs (17) lie
within --tie-threshold of each other (relative) are a near-tie, not a mismatch. Ends at
BenchControl STOP, after --idle-timeout s without a measurement, or on Ctrl-C (130, outputs
written). With RECORDING: the same over a recording (any python-can log format).

Writes OUT/shadow.json: agreement (0..1), near_ties, mismatches, disagreement_runs,
first_divergence (null or an object with the step, time, counter, both vectors and the
model's cost of both). Exit 0 when agreement >= --min-agreement, else 1.
"""


def _fraction(text: str) -> float:
    value = float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be within 0..1, got {text}")
    return value


def _nonnegative(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil shadow``."""
    parser = subparsers.add_parser(
        "shadow", help="passive conformance node: judge a firmware under test per decision",
        description="Run the firmware model beside a firmware under test (live on a bus, or "
        "over a recording) and compare, per measurement, its decision with the one sent.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("config", metavar="CONFIG", help="bench config TOML of the model")
    parser.add_argument("recording", metavar="RECORDING", nargs="?", default=None,
                        help="judge a recording instead of the live bus")
    parser.add_argument("--out", required=True, metavar="DIR", help="where shadow.json goes")
    parser.add_argument("--min-agreement", type=_fraction, default=1.0, metavar="A",
                        help="pass when agreement >= A (default: %(default)s)")
    parser.add_argument("--tie-threshold", type=_nonnegative, default=DEFAULT_TIE_THRESHOLD,
                        metavar="REL", help="relative cost difference of a near-tie "
                        "(default: %(default)s)")
    parser.add_argument("--peer-timeout", type=_nonnegative, default=60.0, metavar="S",
                        help="live: seconds to wait for the first measurement "
                        "(default: %(default)s)")
    parser.add_argument("--idle-timeout", type=_nonnegative, default=5.0, metavar="S",
                        help="live: end after S seconds without a measurement "
                        "(default: %(default)s)")
    add_bus_options(parser, arm=False)
    parser.set_defaults(func=run)


def _bus_options_given(args: argparse.Namespace) -> bool:
    names = ("interface", "channel", "bitrate", "data_bitrate", "bus_kwargs", "timing",
             "use_python_can_config")
    return any(getattr(args, n, None) for n in names) or bool(getattr(args, "fd", False))


def run(args: argparse.Namespace) -> int:
    """Execute ``hil shadow``."""
    config = BenchConfig.from_toml(args.config)
    settings = bus_settings(config.bus, args)
    # live: --e2e-key (a passive listener cannot learn a run's key); a recording: the key
    # of the manifest.json next to it unless --e2e-key says otherwise
    key = e2e_key_of(settings) if args.recording is None else recording_e2e_key(
        args.recording, getattr(args, "e2e_key", None), default=e2e_key_of(settings))
    codec = Codec(node_id=settings.node_id, e2e_key=key)
    shadow = Shadow(config, codec, tie_threshold=args.tie_threshold)
    out = prepare_out_dir(args.out)
    code = 0
    error: BenchError | None = None
    source: dict[str, Any]
    if args.recording is not None:
        if _bus_options_given(args):
            raise ConfigError("bus options (-i/-c/-b/--fd ...) only apply live, without "
                              "RECORDING")
        source = {"recording": str(args.recording)}
        ended_by = shadow_recording(shadow, read_recording(args.recording))
        check_e2e_key_fits(args.recording, shadow.model.receiver.stats, codec)
    else:
        settings = require_standalone_bus(settings)
        source = {"bus": {"interface": settings.interface, "channel": settings.channel,
                          "node_id": settings.node_id}}
        bus = open_settings_bus(settings)
        print(f"shadow: listening on {settings.interface} {settings.channel or ''} "
              f"(node {settings.node_id}; passive, never sends)", file=sys.stderr, flush=True)
        ended_by = "sigint"
        try:
            ended_by = shadow_bus(shadow, bus, peer_timeout=args.peer_timeout,
                                  idle_timeout=args.idle_timeout)
        except KeyboardInterrupt:
            ignore_further_interrupts()
            code = EXIT_INTERRUPTED
        except BenchError as exc:
            ended_by = "peer_lost"
            error = exc
            try:  # frames came, but none under this key
                check_e2e_key_fits(f"{settings.interface} {settings.channel or ''}",
                                   shadow.model.receiver.stats, codec)
            except ConfigError as wrong_key:
                error = wrong_key
        finally:
            bus.shutdown()
    summary = shadow.summary(ended_by=ended_by, min_agreement=args.min_agreement,
                             source=source)
    write_json(out / "shadow.json", summary)
    if error is not None:
        raise error
    tally = shadow.tally
    print(f"shadow: agreement {tally.agreement:.6f} over {tally.compared} decisions "
          f"({tally.equal} equal, {tally.near_ties} near-ties, {tally.mismatches} mismatches "
          f"in {tally.run_count} runs); ended by {ended_by}")
    if tally.first_divergence is not None:
        where = tally.first_divergence.describe("firmware under test sent")
        print(f"shadow: first divergence at {where}")
    if code:
        return code
    if tally.compared == 0:
        print("shadow: no command frame answered a measurement: nothing judged",
              file=sys.stderr)
        return 1
    return 0 if summary["passed"] else 1
