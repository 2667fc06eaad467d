"""``hil move``: command a drive over CAN as a PLC or motion controller would.

Sends drive state commands (``DriveControl``) and moves (``MoveStart`` + ``MoveVelocity`` /
``MovePosition``) to a standalone ``hil firmware`` or a real drive speaking this DBC (after
frames that bring the drive's E2E counter checks in step with this new sender), then
optionally waits until the drive reports a state (its heartbeat's ``DriveState``) or
reaches the target (its position telemetry). Armed like every sender: nothing goes to a
non-virtual bus without ``--arm``.
"""

from __future__ import annotations

import argparse
import secrets
import time
from pathlib import Path
from typing import TYPE_CHECKING

from firmware_model.drive import (
    IMMEDIATE,
    DriveCommand,
    DriveState,
    MotionMove,
    PositionMoveCommand,
    StateCommand,
    VelocityMove,
)
from hil.cli.busargs import (
    add_bus_options,
    bus_settings,
    open_armed_bus,
    refuse_in_process_bus,
    require_standalone_bus,
)
from hil.config import BenchConfig, BusSettings, e2e_key_of
from hil.errors import CheckFailedError, ConfigError, TransportError
from hil.link.codec import Codec
from hil.link.frames import Heartbeat, NodeRole, TelemetryPosition, TelemetrySpeed
from hil.link.motion import MoveRangeError
from hil.link.receiver import FrameReceiver
from hil.link.sequence import DEFAULT_MIN_OK

if TYPE_CHECKING:
    import can

EPILOG = """\
examples:
  hil hub --port 47000 &
  BUS="-i remote -c ws://127.0.0.1:47000/"   CFG=bench_configs/paper_foc.toml
  hil firmware $CFG $BUS --out runs/fw &
  hil plant $CFG --scenario bench_configs/scenarios/hold.toml --no-sequencer $BUS \
      --out runs/pl &
  hil move $BUS --enable --wait-state OperationEnabled
  hil move $BUS --position 2.0 --omega-max 60 --alpha 3000 --wait-target 0.005
  hil move $BUS --velocity 50 --alpha 2000 --at-step 40000
  hil move $BUS --quick-stop --wait-state SwitchOnDisabled
  hil drive $CFG --node-id 5 $BUS &        # a CiA 402 drive on CANopen
  hil move --protocol canopen --node-id 5 $BUS --position 6.283 --omega-max 30 \
      --alpha 1000 --wait-target 0.001
  hil move $CFG --protocol canopen --node-id 5 $BUS --csp bench_configs/scenarios/paper_cycle.toml

exit codes: 0 sent (and the wait condition met), 1 the wait timed out, 2 bad usage or an
unarmed physical bus, 3 bus failure or no heartbeat from the drive.
"""

_STATE_NAMES = {s.name.replace("_", "").lower(): s for s in DriveState}


def _state(text: str) -> DriveState:
    key = text.replace("_", "").replace("-", "").lower()
    if key not in _STATE_NAMES:
        raise argparse.ArgumentTypeError(
            f"unknown drive state {text!r}; one of "
            + ", ".join(s.name.title().replace("_", "") for s in DriveState))
    return _STATE_NAMES[key]


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil move``."""
    parser = subparsers.add_parser(
        "move", help="send moves and drive state commands to a drive on a bus",
        description="Command a drive (a standalone `hil firmware` or a real drive speaking "
        "this DBC) over CAN: state commands first (in the order shutdown, switch on, enable, "
        "disable, quick stop, fault reset), then at most one move.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("config", nargs="?", default=None, metavar="CONFIG",
                        help="bench config whose [bus] and [link] to use (optional)")
    g = parser.add_argument_group("drive state commands (CiA 402)")
    for flag, help_text in (("--shutdown", "switch-on disabled -> ready to switch on"),
                            ("--switch-on", "ready to switch on (or operation enabled) -> "
                             "switched on: power stage on, not driven"),
                            ("--enable", "-> operation enabled"),
                            ("--disable", "disable voltage -> switch-on disabled"),
                            ("--quick-stop", "decelerate to standstill, then disabled"),
                            ("--fault-reset", "fault -> switch-on disabled")):
        g.add_argument(flag, action="store_true", help=help_text)
    m = parser.add_argument_group("move (at most one)")
    kind = m.add_mutually_exclusive_group()
    kind.add_argument("--position", type=float, metavar="RAD",
                      help="position move to this absolute target, rad")
    kind.add_argument("--velocity", type=float, metavar="RAD_S",
                      help="velocity move (ramp) to this speed, rad/s")
    m.add_argument("--omega-max", type=float, default=50.0, metavar="RAD_S",
                   help="speed limit of a position move (default: %(default)s rad/s)")
    m.add_argument("--alpha", type=float, default=2000.0, metavar="RAD_S2",
                   help="acceleration (and deceleration) (default: %(default)s rad/s^2)")
    parser.add_argument("--at-step", type=int, default=None, metavar="K",
                        help="control step at which commands and the move take effect "
                        "(default: at once, the drive's next step)")
    parser.add_argument("--wait-state", type=_state, default=None, metavar="STATE",
                        help="wait until the drive's heartbeat reports STATE "
                        "(e.g. OperationEnabled, SwitchOnDisabled, Fault)")
    parser.add_argument("--wait-target", type=float, default=None, metavar="TOL_RAD",
                        help="after a position move, wait until the drive's position "
                        "estimate is within TOL_RAD of the target and it stands still")
    parser.add_argument("--timeout", type=float, default=30.0, metavar="S",
                        help="how long to wait for heartbeats and conditions "
                        "(default: %(default)s s)")
    c = parser.add_argument_group("CANopen (--protocol canopen: any CiA 402 drive)")
    c.add_argument("--protocol", choices=("hil", "canopen"), default="hil",
                   help="hil: this bench's DBC frames (default); canopen: CiA 402 over "
                   "CANopen through canopen's BaseNode402, --node-id 1..127")
    c.add_argument("--eds", type=Path, default=None, metavar="FILE",
                   help="the drive's EDS (default: dbc/hil_drive.eds, `hil drive`'s)")
    c.add_argument("--csp", default=None, metavar="SCENARIO",
                   help="stream the scenario's moves as cyclic synchronous positions "
                   "(needs CONFIG), one RPDO1 + SYNC per --sync-period")
    c.add_argument("--sync-period", type=float, default=0.001, metavar="S",
                   help="SYNC period of --csp (default: %(default)s s)")
    add_bus_options(parser)
    parser.set_defaults(func=run)


def _items(args: argparse.Namespace) -> tuple[list[StateCommand], MotionMove | None]:
    step = IMMEDIATE if args.at_step is None else args.at_step
    if step != IMMEDIATE and step < 0:
        raise ConfigError(f"--at-step must be >= 0, got {step}")
    commands = [StateCommand(command=cmd, start_step=step) for flag, cmd in (
        ("shutdown", DriveCommand.SHUTDOWN), ("switch_on", DriveCommand.SWITCH_ON),
        ("enable", DriveCommand.ENABLE),
        ("disable", DriveCommand.DISABLE), ("quick_stop", DriveCommand.QUICK_STOP),
        ("fault_reset", DriveCommand.FAULT_RESET)) if getattr(args, flag)]
    move: MotionMove | None = None
    if args.position is not None:
        move = PositionMoveCommand(start_step=step, theta_target=args.position,
                                   omega_max=args.omega_max, alpha=args.alpha)
    elif args.velocity is not None:
        move = VelocityMove(start_step=step, omega_target=args.velocity, alpha=args.alpha)
    if args.wait_target is not None and not isinstance(move, PositionMoveCommand):
        raise ConfigError("--wait-target needs a --position move")
    if not commands and move is None and args.wait_state is None:
        raise ConfigError("nothing to do: give a state command (--enable, ...), a move "
                          "(--position / --velocity) or --wait-state")
    return commands, move


def _drive_heartbeat(bus: can.BusABC, rx: FrameReceiver, timeout: float) -> Heartbeat:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = bus.recv(0.1)
        frame = rx.handle_message(msg) if msg is not None else None
        if frame is not None and isinstance(frame.payload, Heartbeat) \
                and frame.payload.role is NodeRole.FIRMWARE:
            return frame.payload
    raise TransportError(f"no firmware heartbeat within {timeout:.0f} s on "
                         f"{bus.channel_info}: is the drive (`hil firmware`) on this bus?")


def _run_canopen(args: argparse.Namespace) -> int:
    from hil.cli import move_canopen  # noqa: PLC0415

    node_id = args.node_id
    if node_id is None or not 1 <= node_id <= 127:
        raise ConfigError(f"--protocol canopen needs --node-id 1..127, got {node_id}")
    if not 0.0001 <= args.sync_period <= 1.0:
        raise ConfigError(f"--sync-period must be 0.1 ms .. 1 s, got {args.sync_period}")
    if args.csp is None:
        _items(args)  # the same checks of the command line as the hil protocol's
    args.node_id = None  # not the bench's axis id (0..63)
    config = BenchConfig.from_toml(args.config) if args.config else None
    base = config.bus if config is not None else BusSettings()
    settings = bus_settings(base, args, where=f"{args.config}: [bus]" if args.config else "[bus]")
    refuse_in_process_bus(settings, "hil move (the drive is another process)")
    settings = require_standalone_bus(settings)
    bus = open_armed_bus(settings, armed=args.arm,
                         what="CiA 402 commands and set-points (they would move a real axis)")
    try:
        return move_canopen.run(args, bus, node_id, config)
    finally:
        bus.shutdown()


def run(args: argparse.Namespace) -> int:
    """Execute ``hil move``."""
    if args.protocol == "canopen":
        return _run_canopen(args)
    if args.csp is not None or args.eds is not None:
        raise ConfigError("--csp and --eds need --protocol canopen")
    commands, move = _items(args)
    config = BenchConfig.from_toml(args.config) if args.config else None
    base = config.bus if config is not None else BusSettings()
    # the drive adopts a new sender's counters after this many frames in a row
    min_ok = config.link.e2e_min_ok_to_valid if config is not None else DEFAULT_MIN_OK
    settings = bus_settings(base, args, where=f"{args.config}: [bus]" if args.config else "[bus]")
    codec = Codec(node_id=settings.node_id, e2e_key=e2e_key_of(settings))
    try:
        if move is not None:
            move = codec.motion.quantise(move)
    except MoveRangeError as exc:
        raise ConfigError(f"move: {exc}") from exc
    refuse_in_process_bus(settings, "hil move (the drive is another process)")
    settings = require_standalone_bus(settings)
    # the one interlock of every sender (by what the bus is, before the first frame)
    bus = open_armed_bus(settings, armed=args.arm,
                         what="moves and drive commands (they would move a real axis)")
    rx = FrameReceiver(codec)
    try:
        hb = _drive_heartbeat(bus, rx, args.timeout)
        print(f"drive node {settings.node_id}: {hb.drive_state.name if hb.drive_state else '?'}")
        # a new sender: bring the drive's E2E sequence checks of our streams in step first
        for frame in codec.motion.sync_frames(secrets.randbelow(256), min_ok):
            _send(bus, frame, settings.fd)
        for cmd in commands:
            _send(bus, codec.motion.encode_state_command(cmd), settings.fd)
            print(f"sent {cmd.command.name.lower()}"
                  + ("" if cmd.start_step == IMMEDIATE else f" at step {cmd.start_step}"))
        if move is not None:
            for frame in codec.motion.encode_move(move):
                _send(bus, frame, settings.fd)
            print(f"sent {move}")
        return _wait(args, bus, rx, move)
    finally:
        bus.shutdown()


def _send(bus: can.BusABC, frame: tuple[int, bytes], fd: bool) -> None:
    from hil.link.bus import make_message  # noqa: PLC0415

    bus.send(make_message(frame[0], frame[1], fd=fd))


def _wait(args: argparse.Namespace, bus: can.BusABC, rx: FrameReceiver,
          move: MotionMove | None) -> int:
    want_state: DriveState | None = args.wait_state
    tol: float | None = args.wait_target
    if want_state is None and tol is None:
        return 0
    target = move.theta_target if isinstance(move, PositionMoveCommand) else None
    deadline = time.monotonic() + args.timeout
    state_ok = want_state is None
    theta = omega = float("nan")
    last_state: DriveState | None = None
    while time.monotonic() < deadline:
        msg = bus.recv(0.1)
        frame = rx.handle_message(msg) if msg is not None else None
        if frame is None:
            continue
        p = frame.payload
        if isinstance(p, Heartbeat) and p.role is NodeRole.FIRMWARE:
            last_state = p.drive_state
            state_ok = state_ok or p.drive_state is want_state
        elif isinstance(p, TelemetryPosition):
            theta = p.theta_hat
        elif isinstance(p, TelemetrySpeed):
            omega = p.omega_hat
        on_target = (tol is None or (target is not None and abs(theta - target) <= tol
                                     and abs(omega) < 0.5))  # 0.5 rad/s: at standstill
        if state_ok and on_target:
            if target is not None:
                print(f"on target: theta {theta:.5f} rad (target {target:.5f}), "
                      f"omega {omega:.3f} rad/s")
            if want_state is not None:
                print(f"drive state {want_state.name}")
            return 0
    raise CheckFailedError(
        f"timed out after {args.timeout:.0f} s: drive state "
        f"{last_state.name if last_state else '?'}"
        + (f", theta {theta:.5f} rad (target {target})" if target is not None else ""))
