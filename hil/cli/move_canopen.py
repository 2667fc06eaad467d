"""``hil move --protocol canopen``: command any CiA 402 drive through ``canopen.BaseNode402``.

SI units in, the drive's own units out: the factor group (0x608F position encoder
resolution, 0x6091 gear ratio, 0x6092 feed constant) is read by SDO once, so a move of
``--position 6.283`` rad is one motor revolution on any drive whatever its user units.
``--csp SCENARIO`` streams the scenario's moves as cyclic synchronous positions, one
RPDO1 (controlword + target position) and one SYNC per ``--sync-period``.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import canopen

from hil.canopen import cia402 as sm
from hil.canopen.objects import CSP, PP, PV, eds_path
from hil.errors import CheckFailedError, ConfigError, TransportError

if TYPE_CHECKING:
    import argparse

    import can

    from hil.config import BenchConfig

logging.getLogger("canopen.profiles.p402").setLevel(logging.ERROR)  # SDO by design

ENABLE = sm.CW_SWITCH_ON | sm.CW_ENABLE_VOLTAGE | sm.CW_QUICK_STOP | sm.CW_ENABLE_OPERATION


@dataclass(frozen=True, slots=True)
class Units:
    """The drive's position user units per radian of the motor (from its factor group)."""

    per_rad: float

    @classmethod
    def read(cls, node: canopen.BaseNode402) -> Units:
        """By SDO: 0x608F, 0x6091, 0x6092 (a drive without them: encoder increments)."""
        try:
            inc, revs = node.sdo[0x608F][1].raw, node.sdo[0x608F][2].raw
            gear_motor, gear_shaft = node.sdo[0x6091][1].raw, node.sdo[0x6091][2].raw
            feed, feed_shaft = node.sdo[0x6092][1].raw, node.sdo[0x6092][2].raw
        except canopen.SdoAbortedError as exc:
            raise ConfigError(f"the drive's factor group cannot be read: {exc}") from exc
        if not all((inc, revs, gear_motor, gear_shaft, feed, feed_shaft)):
            return cls(65536 / (2 * math.pi))
        del inc, revs  # the user units follow from feed and gear alone (CiA 402 6.3)
        return cls(feed / feed_shaft * gear_shaft / gear_motor / (2 * math.pi))


def deaf_to_own_rpdos(node: canopen.BaseNode402) -> None:
    """Stop ``canopen`` from receiving the master's own RPDOs.

    ``canopen`` subscribes every PDO map it read, RPDOs too. On a bus that hands a sender
    its own frames back (udp_multicast) two echoes of an RPDO set the map's ``period``,
    ``is_periodic`` turns true, and ``BaseNode402.controlword`` stops transmitting (it
    expects a periodic task to carry the new value): the drive never sees the command.
    """
    network, maps = node.network, node.rpdo.map
    for pdo_map in maps.values() if maps is not None else ():
        if pdo_map.on_message in network.subscribers.get(pdo_map.cob_id, []):
            network.unsubscribe(pdo_map.cob_id, pdo_map.on_message)
        pdo_map.period = None


def _cia_name(state_name: str) -> str:
    return state_name.replace("_", " ")


def _wait_state(node: canopen.BaseNode402, want: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while node.state != want:
        if time.monotonic() > deadline:
            raise CheckFailedError(f"timed out after {timeout:.0f} s: drive state "
                                   f"{node.state}, not {want}")
        try:
            node.check_statusword(timeout=0.5)  # type: ignore[no-untyped-call]
        except RuntimeError:
            node.sdo[0x6041].raw  # noqa: B018  (no TPDO: ask)


def run(args: argparse.Namespace, bus: can.BusABC, node_id: int,
        config: BenchConfig | None) -> int:
    """Execute the move on ``bus`` (already opened through the arming check)."""
    network = canopen.Network(bus)
    network.connect()
    try:
        node = canopen.BaseNode402(  # type: ignore[no-untyped-call]
            node_id, str(args.eds or eds_path()))
        network.add_node(node)
        try:
            node.nmt.wait_for_heartbeat(args.timeout)
        except canopen.nmt.NmtError:
            raise TransportError(f"no heartbeat of CANopen node {node_id} within "
                                 f"{args.timeout:.0f} s on {bus.channel_info}") from None
        units = Units.read(node)
        node.nmt.state = "PRE-OPERATIONAL"
        node.setup_402_state_machine()  # type: ignore[no-untyped-call]
        deaf_to_own_rpdos(node)
        node.nmt.state = "OPERATIONAL"
        if 0x6041 in node.tpdo_pointers:
            node.check_statusword(timeout=2.0)  # type: ignore[no-untyped-call]
        print(f"CANopen node {node_id}: {node.state}, {units.per_rad:.6g} units/rad")
        return _commands(args, node, units, config)
    finally:
        network.disconnect()


def _commands(args: argparse.Namespace, node: canopen.BaseNode402, units: Units,
              config: BenchConfig | None) -> int:
    t = args.timeout
    if args.fault_reset:
        node.controlword = 0
        node.controlword = sm.CW_FAULT_RESET
        _wait_state(node, "SWITCH ON DISABLED", t)
        print("sent fault reset")
    if args.shutdown:
        node.state = "READY TO SWITCH ON"
        print("sent shutdown")
    if args.switch_on:
        node.state = "SWITCHED ON"
        print("sent switch on")
    if args.enable or args.position is not None or args.velocity is not None or args.csp:
        node.state = "OPERATION ENABLED"
        print("drive state OPERATION ENABLED" if args.enable else "enabled")
    if args.disable:
        node.state = "SWITCH ON DISABLED"
        print("sent disable")
    if args.quick_stop:
        node.controlword = sm.CW_ENABLE_VOLTAGE
        print("sent quick stop")
    target = None
    if args.position is not None:
        node.sdo[0x6060].raw = PP
        node.sdo[0x6081].raw = round(args.omega_max * units.per_rad)
        node.sdo[0x6083].raw = round(args.alpha * units.per_rad)
        node.sdo[0x6084].raw = round(args.alpha * units.per_rad)
        target = round(args.position * units.per_rad)
        node.sdo[0x607A].raw = target
        node.controlword = ENABLE | sm.CW_NEW_SET_POINT | sm.CW_CHANGE_SET_IMMEDIATELY
        node.controlword = ENABLE
        print(f"sent position {args.position} rad = {target} units")
    elif args.velocity is not None:
        node.sdo[0x6060].raw = PV
        node.sdo[0x6083].raw = round(args.alpha * units.per_rad)
        node.sdo[0x60FF].raw = round(args.velocity * units.per_rad)
        print(f"sent velocity {args.velocity} rad/s")
    if args.csp:
        if config is None:
            raise ConfigError("--csp needs a CONFIG (its scenario parser and [bus])")
        _stream(node, units, config.with_scenario(args.csp), args.sync_period)
    return _wait(args, node, units, target)


def _stream(node: canopen.BaseNode402, units: Units, config: BenchConfig,
            period: float) -> None:
    """The scenario's moves as one target position per SYNC, paced by the wall clock."""
    from firmware_model.ramp import RampGenerator  # noqa: PLC0415

    gen = RampGenerator(config.scenario.moves)
    start = int(node.sdo[0x6064].raw)
    node.sdo[0x1006].raw = round(period * 1e6)
    node.sdo[0x60C2][1].raw = round(period * 1e3)
    node.sdo[0x60C2][2].raw = -3
    node.sdo[0x6060].raw = CSP
    assert node.id is not None
    cob = 0x200 + node.id
    count = round(config.scenario.duration / period)
    t0 = time.perf_counter()
    late = 0
    for n in range(1, count + 1):
        target = start + round(gen.reference(n * period)[0] * units.per_rad)
        node.network.send_message(cob, ENABLE.to_bytes(2, "little") +
                                  target.to_bytes(4, "little", signed=True))
        node.network.send_message(0x80, b"")
        wait = t0 + n * period - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        else:
            late += 1
    print(f"streamed {count} cyclic positions at {period * 1e3:g} ms ({late} late)")


def _wait(args: argparse.Namespace, node: canopen.BaseNode402, units: Units,
          target: int | None) -> int:
    want = _cia_name(args.wait_state.name) if args.wait_state is not None else None
    if want is not None:
        _wait_state(node, want, args.timeout)
        print(f"drive state {args.wait_state.name}")
    if args.wait_target is None:
        return 0
    if target is None:
        raise ConfigError("--wait-target needs a --position move")
    tol = args.wait_target * units.per_rad
    deadline = time.monotonic() + args.timeout
    while time.monotonic() < deadline:
        word = int(node.sdo[0x6041].raw)
        position = int(node.sdo[0x6064].raw)
        if word & sm.SW_TARGET_REACHED and abs(position - target) <= tol:
            print(f"on target: {position / units.per_rad:.5f} rad "
                  f"(target {target / units.per_rad:.5f})")
            return 0
        time.sleep(0.02)
    raise CheckFailedError(f"timed out after {args.timeout:.0f} s: not on target "
                           f"({target} units)")
