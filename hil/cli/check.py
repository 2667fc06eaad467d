"""``hil check``: frame budget per control period and bus load; refuse what cannot fit."""

from __future__ import annotations

import argparse
import math
import sys
from typing import TYPE_CHECKING

from hil.cli.busargs import add_bus_options, bus_settings
from hil.cli.common import load_config
from hil.config import BenchMode, e2e_key_of
from hil.feasibility import cycle_feasibility
from hil.link.budget import LinkCheck, background_traffic, check_link
from hil.link.catalogue import check_sensors_fit
from hil.link.codec import GATE_COMMAND, MEASUREMENT, PWM_COMMAND, Codec
from hil.runtime.firmware_node import TELEMETRY_PERIOD

if TYPE_CHECKING:
    from hil.link.wire import ControlBudget

EPILOG = """\
examples:
  hil check bench_configs/paper_mpc_position_designed.toml
  hil check bench_configs/paper_foc.toml --mode realtime -i pcan -c PCAN_USBBUS1 -b 1000000
  hil check bench_configs/paper_foc.toml --mode realtime -i pcan -c PCAN_USBBUS1 \\
      -b 1000000 --fd --data-bitrate 5000000 --telemetry-rate 100 --truth-rate 0

exit codes: 0 fits (or lockstep on a virtual bus, never refused), 1 the working cycle is
infeasible (the peak current it needs, (J alpha + B omega + T_l)/k_t, exceeds i_max, or its
peak voltage exceeds U_dc/sqrt(3); the numbers are printed), 2 the configuration cannot
fit its bus (the message gives the achievable period) or is invalid.
Wire times: ISO 11898-1 frame lengths, best case without / worst case with maximal bit
stuffing; each control frame may be blocked once by a background frame.
"""


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil check``."""
    parser = subparsers.add_parser(
        "check",
        help="wire time, frame budget and bus load of a config; refuse what cannot fit",
        description="Compute the CAN wire time of the measurement and command frames, the "
        "round trip per control period and the bus load with heartbeats, telemetry and "
        "ground truth, for the config's [bus] and [timing] (command-line options override "
        "them). A real-time or physical-bus configuration that cannot fit is refused.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("config", metavar="CONFIG", help="bench config TOML (see bench_configs/)")
    parser.add_argument(
        "--mode",
        choices=[m.value for m in BenchMode],
        default=None,
        help="override [timing] mode",
    )
    parser.add_argument(
        "--time-scale", type=float, default=None, metavar="X", help="override [timing] time_scale"
    )
    parser.add_argument(
        "--telemetry-rate",
        type=float,
        default=None,
        metavar="HZ",
        help="firmware telemetry rate, 3 frames each (default: what the nodes send, one group "
        "per ms of simulated time = 1000/time_scale Hz of wall time; 0 = off)",
    )
    parser.add_argument(
        "--truth-rate",
        type=float,
        default=None,
        metavar="HZ",
        help="plant ground-truth rate, 2 frames each (default: as --telemetry-rate; 0 = off)",
    )
    parser.add_argument(
        "--heartbeat-rate",
        type=float,
        default=10.0,
        metavar="HZ",
        help="heartbeat rate per node (default: %(default)s)",
    )
    add_bus_options(parser, arm=False)
    parser.set_defaults(func=run)


def _us(seconds: float) -> str:
    return f"{seconds * 1e6:8.1f}"


def render(check: LinkCheck, *, controller: str, name: str) -> str:
    """The report ``hil check`` prints (pure)."""
    lines = [f"config {name}: controller {controller}"]
    mode = "real time" if check.realtime else "lockstep"
    bus = f"{check.interface} {check.channel or ''}".strip()
    kind = "virtual" if check.virtual else "physical"
    lines.append(f"bus {bus} ({kind}); mode {mode}")
    period = f"control period {check.control_period * 1e6:.1f} µs"
    if check.wall_period is not None:
        period += (
            f", time_scale {check.time_scale:g} -> wall period {check.wall_period * 1e6:.1f} µs"
        )
    lines.append(period)
    budget = check.budget
    if budget is not None:
        lines.extend(_render_budget(budget))
    else:
        lines.append("no bit timing (virtual bus without a bitrate): no wire-time figures")
    if check.achievable_period is not None:
        if math.isinf(check.achievable_period):
            lines.append("achievable period: none (the background frames fill the bus)")
        else:
            lines.append(
                f"achievable period: {check.achievable_period * 1e6:.1f} µs "
                f"(time_scale >= {check.min_time_scale or 0.0:.2f})"
            )
    lines.extend(f"note: {n}" for n in check.notes)
    if check.refused:
        lines.extend(f"REFUSED: {r}" for r in check.reasons)
    else:
        lines.append("OK: fits")
    return "\n".join(lines)


def _render_budget(b: ControlBudget) -> list[str]:
    lines = [f"bit timing: {b.timing.describe()}"]
    lines.append(
        f"{'frame':<28}{'bytes':>6}{'bits':>10}{'µs best':>10}{'µs worst':>10}"
        f"{'rate/s':>9}{'load %':>13}"
    )
    per_period = 1.0 / b.period
    rows = [("Measurement", b.measurement, per_period), ("Command", b.command, per_period)]
    for name, ft, rate in rows:
        lines.append(
            f"{name:<28}{ft.bits.payload_bytes:>6}{ft.bits.best:>5}..{ft.bits.worst:<3}"
            f"{_us(ft.best):>10}{_us(ft.worst):>10}{rate:>9.0f}"
            f"{100 * ft.best * rate:>6.1f}..{100 * ft.worst * rate:<5.1f}"
        )
    for s in b.background.streams:
        ft = s.time
        lines.append(
            f"{s.traffic.name:<28}{ft.bits.payload_bytes:>6}{ft.bits.best:>5}..{ft.bits.worst:<3}"
            f"{_us(ft.best):>10}{_us(ft.worst):>10}{s.traffic.rate_hz:>9.0f}"
            f"{100 * s.load_best:>6.1f}..{100 * s.load_worst:<5.1f}"
        )
    lines.append(
        f"round trip measurement + command: {b.round_trip_best * 1e6:.1f} µs best, "
        f"{b.round_trip_worst * 1e6:.1f} µs worst (incl. 2 x {b.blocking * 1e6:.1f} µs blocking)"
    )
    lines.append(
        f"bus load at this period: {100 * b.load_best:.1f} % best, {100 * b.load_worst:.1f} % "
        f"worst (background {100 * b.background.load_worst:.1f} %)"
    )
    return lines


def run(args: argparse.Namespace) -> int:
    """Execute ``hil check``: 0 fits, 1 infeasible cycle, 2 refused."""
    config = load_config(args)
    settings = bus_settings(config.bus, args, where=f"{args.config}: [bus]")
    mode = BenchMode(args.mode) if args.mode else config.timing.mode
    time_scale = args.time_scale if args.time_scale is not None else config.timing.time_scale
    codec = Codec(node_id=settings.node_id, e2e_key=e2e_key_of(settings))
    check_sensors_fit(config, codec)
    # the nodes send one telemetry / truth group per TELEMETRY_PERIOD of simulated time
    node_rate = 1.0 / (TELEMETRY_PERIOD * time_scale)
    kind = config.firmware.kind
    command = PWM_COMMAND if kind.value == "foc" else GATE_COMMAND
    check = check_link(
        realtime=mode is BenchMode.REALTIME,
        interface=settings.interface,
        channel=settings.channel,
        bitrate=settings.bitrate,
        fd=settings.fd,
        data_bitrate=settings.data_bitrate,
        control_period=config.control_period,
        time_scale=time_scale,
        measurement_bytes=codec.lengths[MEASUREMENT],
        command_bytes=codec.lengths[command],
        background=background_traffic(
            codec,
            telemetry_rate_hz=node_rate if args.telemetry_rate is None else args.telemetry_rate,
            truth_rate_hz=node_rate if args.truth_rate is None else args.truth_rate,
            heartbeat_rate_hz=args.heartbeat_rate,
        ),
    )
    print(render(check, controller=kind.value, name=config.name))
    feasibility = cycle_feasibility(config)
    print("\n".join(feasibility.describe()))
    if check.refused:
        print(f"error: {'; '.join(check.reasons)}", file=sys.stderr)
        return 2
    if not feasibility.feasible:
        print(f"error: infeasible cycle: {'; '.join(feasibility.problems)}", file=sys.stderr)
        return 1
    return 0
