"""The virtual CiA 402 servo drive: a ``canopen`` LocalNode with the bench's axis behind it.

``canopen.LocalNode`` gives the object dictionary (from ``dbc/hil_drive.eds``), the SDO
server, the NMT slave with its heartbeat producer and the EMCY producer. What a device needs
beyond that is here: the SYNC consumer (0x1005/0x1006), TPDOs on SYNC (types 0..240) and on
events (254/255: statusword changes, NMT start, inhibit time, event timer), RPDOs applied on
reception (254/255) or at the next SYNC (0..240), the heartbeat consumer (0x1016), the CiA
402 state machine with its quick-stop and fault reactions, the EMCY frames of faults.

Time. With ``sync_clock`` the physics advances exactly 0x1006 per SYNC received and never
otherwise; everything that changes the axis (each object write that took effect, each SYNC,
each fault not caused by the physics) is recorded in :attr:`VirtualDrive.inputs`, and
:meth:`VirtualDrive.replay` feeds such a record back without a bus: the same bits. Without
it a ticker thread steps the physics on the wall clock and SYNC only latches and triggers PDOs.

All handlers (the bus' notifier thread, the ticker) run under one lock.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import TYPE_CHECKING, Any

import canopen
from canopen.objectdictionary import ODVariable
from canopen.sdo.exceptions import SdoAbortedError

from hil.canopen import cia402 as sm
from hil.canopen import objects as ob
from hil.canopen.axis import Axis
from hil.canopen.modes import Factors, Inputs, Motion
from hil.canopen.pdo import Pdo, pack, read_pdo, unpack
from hil.canopen.writes import check_write
from hil.plant.params import LatchCause

if TYPE_CHECKING:
    import can

    from hil.config import BenchConfig
    from hil.runtime.offline import RunSink

logger = logging.getLogger(__name__)

TICK_S = 0.001
"""Ticker period: event timers, inhibit times, heartbeat consumer, real-time physics."""
MAX_CATCH_UP_S = 0.05
"""Real time: a host that falls further behind the wall clock skips ahead (counted in
:attr:`VirtualDrive.late_ticks`)."""
TICK_BUDGET_S = 0.005
"""Real time: wall time a tick may spend on the physics before its duties come again."""
SLICE_STEPS = 40
"""Real time: control steps advanced per hold of the lock."""

_CAUSE_CODE = {LatchCause.OVER_CURRENT: ob.EMCY_OVER_CURRENT,
               LatchCause.OVER_SPEED: ob.EMCY_OVER_SPEED,
               LatchCause.OVER_VOLTAGE: ob.EMCY_OVER_VOLTAGE}
_INPUT_OBJECTS = frozenset({0x1006, 0x6007, 0x6040, 0x605A, 0x605D, 0x605E, 0x6060, 0x6065,
                            0x6066, 0x6067, 0x6068, 0x606D, 0x606E, 0x6071, 0x607A, 0x607C,
                            0x607D, 0x6081, 0x6083, 0x6084, 0x6085, 0x608F, 0x6091, 0x6092,
                            0x6098, 0x6099, 0x609A, 0x60C2, 0x60FF})
"""Objects whose writes change what the axis does (recorded for the replay)."""


class VirtualDrive:
    """One CiA 402 node (``node_id`` 1..127) on ``bus`` (None: a replay, nothing sent)."""

    def __init__(self, config: BenchConfig, node_id: int, bus: can.BusABC | None, *,
                 sync_clock: bool = False, sink: RunSink | None = None) -> None:
        if not 1 <= node_id <= 127:
            raise ValueError(f"CANopen node id must be 1..127, got {node_id}")
        self.config = config
        self.node_id = node_id
        self.sync_clock = sync_clock
        self.axis = Axis(config, sink)
        self.motion = Motion(self.axis)
        self.od = ob.load_od(node_id)
        self.node = canopen.LocalNode(node_id, self.od)
        self.lock = threading.RLock()
        self.state = sm.State.NOT_READY_TO_SWITCH_ON
        self.transitions: list[dict[str, Any]] = []
        self.emcy: list[dict[str, Any]] = []
        self.inputs: list[list[Any]] = []
        """The record: ["w", index, sub, hex] writes, ["s"] SYNCs, ["f", code] faults."""
        self.syncs = 0
        self.late_ticks = 0
        self._cw = 0
        self._error = 0
        self._fe_since: float | None = None
        self._reaction_end = -1
        self._qs_end = -1
        self._fault_code = 0
        self._latched_rpdo: dict[int, bytes] = {}
        self._tpdo: dict[int, Pdo] = {}
        self._rpdo: dict[int, Pdo] = {}
        self._last_sent: dict[int, tuple[float, bytes]] = {}
        self._pending_tpdo: set[int] = set()
        self._last_status = -1
        self._refreshed: tuple[int, bool] | None = None
        """(step, heartbeat lost) of the last :meth:`_refresh`: what the outputs depend on
        between the events that refresh them (writes, SYNCs)."""
        self._hb_seen: float | None = None
        self._hb_lost = False
        self._stop = threading.Event()
        self._ticker: threading.Thread | None = None
        self.network: canopen.Network | None = None
        rated = config.firmware.motor.k_t * config.firmware.i_max  # N*m at i_max
        self.rated_torque = round(rated * 1000.0)  # 0x6076, mN*m
        self._put(0x6076, 0, self.rated_torque)
        self._put(0x6502, 0, ob.SUPPORTED_MODES)
        # the heartbeat producer is the ticker's (below), not NmtSlave's send_periodic: a
        # python-can-remote server runs periodic tasks itself, and the hub's must not
        self.node._write_callbacks.remove(self.node.nmt.on_write)
        self.node.add_write_callback(self._on_write)  # type: ignore[no-untyped-call]
        self._hb_sent = -math.inf
        if bus is not None:
            self.network = canopen.Network(bus)
            self.network.add_node(self.node)
            self.network.subscribe(0, self._after_nmt)
            self.network.subscribe(self._sync_cob(), self._on_sync)
        self._reload_pdos()
        if self.network is not None:
            self.network.connect()
        self._refresh()

    # ----------------------------------------------------------------- start/stop
    def start(self) -> None:
        """Boot: NOT READY TO SWITCH ON -> SWITCH ON DISABLED, boot-up, PRE-OPERATIONAL."""
        with self.lock:
            self._go(sm.State.SWITCH_ON_DISABLED, "initialised")
            if self.network is not None:
                self._boot()
            self._refresh()
        self._start_ticker()

    def _boot(self) -> None:
        """PRE-OPERATIONAL, then the boot-up frame (the heartbeat follows from the ticker).

        In this order: a master answers the boot-up with NMT start at once, and canopen's
        NMT slave handles it on the notifier thread without our lock; set after the frame,
        PRE-OPERATIONAL could overwrite the OPERATIONAL it had already set."""
        self.node.nmt._state = 127  # PRE-OPERATIONAL
        self._hb_sent = -math.inf
        self._send(0x700 + self.node_id, b"\x00")

    def _heartbeat_producer(self, now: float) -> None:
        period = int(self.get(0x1017)) * 1e-3
        if period > 0 and now - self._hb_sent >= period:
            self._hb_sent = now
            self._send(0x700 + self.node_id, bytes([self.node.nmt._state]))

    def _start_ticker(self) -> None:
        if self.network is None:
            return
        self._ticker = threading.Thread(target=self._tick_loop, name="hil-drive-tick",
                                        daemon=True)
        self._ticker.start()

    def close(self) -> None:
        """Stop the ticker and leave the bus (the caller shuts the bus down)."""
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join(2.0)
        if self.network is not None:
            if self.network.notifier is not None:
                self.network.notifier.stop(5.0)

    # ---------------------------------------------------------------- data helpers
    def _var(self, index: int, sub: int) -> ODVariable:
        obj = self.od[index]
        var = obj if isinstance(obj, ODVariable) else obj[sub]
        assert isinstance(var, ODVariable)
        return var

    def _put(self, index: int, sub: int, value: int) -> None:
        self.node.data_store.setdefault(index, {})[sub] = self._var(index, sub).encode_raw(value)

    def get(self, index: int, sub: int = 0) -> Any:
        """An object's current value (decoded)."""
        return self._var(index, sub).decode_raw(self.node.get_data(index, sub))

    def _send(self, cob: int, data: bytes) -> None:
        if self.network is None or self.network.bus is None:
            return
        try:
            self.network.send_message(cob, data)
        except Exception as exc:  # the bus went away: the run ends on its own
            logger.warning("send 0x%X failed: %s", cob, exc)

    def _sync_cob(self) -> int:
        return int(self.get(0x1005)) & 0x7FF

    @property
    def nmt_state(self) -> str:
        """The NMT state (``canopen``'s name)."""
        return self.node.nmt.state

    def _inputs(self) -> Inputs:
        g = self.get
        period = g(0x60C2, 1) * 10.0 ** g(0x60C2, 2)
        return Inputs(cw=self._cw, target_position=g(0x607A), target_velocity=g(0x60FF),
                      profile_velocity=g(0x6081), profile_acceleration=g(0x6083),
                      profile_deceleration=g(0x6084), position_window=g(0x6067),
                      position_window_ms=g(0x6068), velocity_window=g(0x606D),
                      velocity_window_ms=g(0x606E), home_offset=g(0x607C),
                      homing_method=g(0x6098), homing_speed_zero=g(0x6099, 2),
                      homing_acceleration=g(0x609A), limit_min=g(0x607D, 1),
                      limit_max=g(0x607D, 2),
                      interpolation_s=period if period > 0 else self.cycle_s,
                      target_torque_nm=g(0x6071) * self.rated_torque * 1e-6)

    @property
    def cycle_s(self) -> float:
        """0x1006 in seconds (0: no SYNC period configured)."""
        return float(self.get(0x1006)) * 1e-6

    # ---------------------------------------------------------------- SDO writes
    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        with self.lock:
            check_write(self.node, index, subindex, data, counts=self.axis.counts,
                        period=self.axis.period if self.sync_clock else None)
            if index in _INPUT_OBJECTS:
                self.inputs.append(["w", index, subindex, bytes(data).hex()])
            # the store happens after the callbacks: store first so the handlers see it
            self.node.data_store.setdefault(index, {})[subindex] = bytes(data)
            self._apply_write(index, subindex, od.decode_raw(data))

    def _apply_write(self, index: int, sub: int, value: Any) -> None:
        if index in ob.PDO_PARAMS:
            self._reload_pdos()
        elif index in ob.FACTOR_GROUP:
            g = self.get
            self.motion.factors = Factors.of(g(0x6092, 1), g(0x6092, 2), g(0x6091, 1),
                                             g(0x6091, 2), g(0x608F, 1), g(0x608F, 2))
        elif index == 0x1005 and self.network is not None:
            self.network.subscribers.pop(self._sync_cob(), None)
            self.network.subscribe(int(value) & 0x7FF, self._on_sync)
        elif index == 0x1016:
            self._hb_seen, self._hb_lost = None, False
            if self.network is not None:
                node = (int(value) >> 16) & 0x7F
                self.network.subscribe(0x700 + node, self._on_heartbeat)
        elif index == 0x6040:
            self._controlword(int(value))
        elif index == 0x6060:
            self.motion.set_mode(int(value))
        elif index == 0x60FF and self.state is sm.State.OPERATION_ENABLED \
                and self.motion.mode == ob.PV:
            self.motion.velocity_target(self._inputs())
        self._refresh()

    # ---------------------------------------------------------------- state machine
    def _go(self, new: sm.State, cause: str) -> None:
        if new is self.state:
            return
        self.transitions.append({"step": self.axis.k, "t_s": self.axis.t,
                                 "from": self.state.name, "to": new.name, "cause": cause})
        self.state = new

    def _controlword(self, cw: int) -> None:
        prev, self._cw = self._cw, cw
        old = self.state
        new = sm.next_state(old, cw, prev, quick_stop_option=self.get(0x605A))
        if new is not old:
            self._enter(new, sm.command_of(cw))
        if self.state is sm.State.OPERATION_ENABLED:
            self.motion.controlword(cw, self._inputs())

    def _enter(self, new: sm.State, cause: str) -> None:
        old = self.state
        s = sm.State
        self._go(new, cause)
        if new is s.OPERATION_ENABLED and old is not s.QUICK_STOP_ACTIVE:
            self.axis.enable()
            self.motion.enabled()
            self.motion.set_mode(self.motion.mode)
        elif new is s.QUICK_STOP_ACTIVE:
            self._quick_stop()
        elif old in sm.RUNNING and new not in sm.RUNNING and new is not s.FAULT:
            self.axis.disable()
        elif old is s.FAULT and new is s.SWITCH_ON_DISABLED:
            self.axis.fault_reset()
            self._error = 0
            self._put(0x603F, 0, 0)
            self._put(0x1001, 0, 0)
            self._send(0x80 + self.node_id, bytes(8))  # EMCY: error reset
            self.emcy.append({"t_s": self.axis.t, "code": 0, "register": 0})

    def _ramp_stop(self, decel_index: int) -> int:
        """Ramp the speed demand to 0 with the deceleration of ``decel_index``: the step it ends."""
        alpha = max(self.motion.rad_of_user_rate(self.get(decel_index)), 1e-9)
        omega = self.axis.omega_demand
        self.axis.ramp_to(0.0, alpha)
        return self.axis.k + max(1, math.ceil(abs(omega) / alpha / self.axis.period - 1e-9))

    def _quick_stop(self) -> None:
        option = self.get(0x605A)
        if option == 0:
            self.axis.disable()
            self._go(sm.State.SWITCH_ON_DISABLED, "quick stop: disable drive (605A = 0)")
            return
        self._qs_end = self._ramp_stop(0x6084 if option in (1, 5) else 0x6085)

    def raise_fault(self, code: int, cause: str) -> None:
        """A fault: EMCY, 0x603F, error register, FAULT REACTION ACTIVE with 0x605E's reaction."""
        if self.state in (sm.State.FAULT, sm.State.FAULT_REACTION_ACTIVE):
            return
        register = ob.ERROR_REGISTER.get(code, 0x01)
        self._error = code
        self._put(0x603F, 0, code)
        self._put(0x1001, 0, register)
        self._send(0x80 + self.node_id, code.to_bytes(2, "little") + bytes([register]) +
                   bytes(5))
        self.emcy.append({"t_s": self.axis.t, "code": code, "register": register,
                          "cause": cause})
        was_running = self.state in sm.RUNNING
        self._go(sm.State.FAULT_REACTION_ACTIVE, cause)
        option = self.get(0x605E)
        if not was_running or option == 0 or self.axis.latch_cause != LatchCause.NONE:
            self._reaction_end = self.axis.k  # nothing to ramp: FAULT at the next cycle
            self.axis.disable()
        else:
            self._reaction_end = self._ramp_stop(0x6084 if option == 1 else 0x6085)
        self._fault_code = code

    def _supervise(self) -> None:
        """After the axis advanced: trips, reactions ending, following error, modes."""
        axis, s = self.axis, sm.State
        cause = axis.latch_cause
        if cause != LatchCause.NONE and self.state not in (s.FAULT, s.FAULT_REACTION_ACTIVE):
            code = next((c for flag, c in _CAUSE_CODE.items() if cause & flag), ob.EMCY_GENERIC)
            self.raise_fault(code, f"power stage: {cause!r}")
        if self.state is s.FAULT_REACTION_ACTIVE and axis.k > self._reaction_end:
            axis.disable()
            axis.fault(f"EMCY 0x{self._fault_code:04X}")
            self._go(s.FAULT, "fault reaction finished")
        if self.state is s.QUICK_STOP_ACTIVE and axis.k >= self._qs_end:
            option = self.get(0x605A)
            if option not in sm.QUICK_STOP_STAYS:
                axis.disable()
                self._go(s.SWITCH_ON_DISABLED, "quick stop finished")
        if self.state is s.OPERATION_ENABLED:
            self.motion.update(self._inputs())
            self._following_error()

    def _following_error(self) -> None:
        window = self.get(0x6065)
        if self.motion.mode not in (ob.PP, ob.CSP, ob.HM) or window == 0xFFFFFFFF:
            self._fe_since = None
            return
        if abs(self.following_error()) > window:
            if self._fe_since is None:
                self._fe_since = self.axis.t
            if self.axis.t - self._fe_since >= self.get(0x6066) * 1e-3:
                self.raise_fault(ob.EMCY_FOLLOWING_ERROR, "following error")
        else:
            self._fe_since = None

    def following_error(self, theta_demand: float | None = None) -> int:
        """0x60F4: position demand (rad; default the axis') - position actual, user units."""
        theta = self.axis.theta_demand if theta_demand is None else theta_demand
        demand = theta / self.axis.rad_per_count
        return round((demand - self.axis.count) * self.motion.factors.user_per_increment)

    # ---------------------------------------------------------------- outputs
    def _refresh(self) -> None:
        """Actual values and the statusword into the OD; event TPDOs on a change."""
        axis, m = self.axis, self.motion
        self._refreshed = (axis.k, self._hb_lost)
        theta_demand = axis.theta_demand  # the program's reference: evaluated once
        fe = self.following_error(theta_demand)
        self._put(0x6064, 0, m.to_user(axis.count))
        self._put(0x6062, 0, m.to_user(theta_demand / axis.rad_per_count))
        self._put(0x60F4, 0, fe)
        self._put(0x606C, 0, m.user_rate(axis.omega_hat) if axis.drive.running else 0)
        torque = round(axis.torque_hat / (self.rated_torque * 1e-3) * 1000.0)
        self._put(0x6077, 0, max(-32768, min(32767, torque)))
        self._put(0x6061, 0, m.mode)
        reached, b12, b13 = False, False, False
        if self.state is sm.State.OPERATION_ENABLED:
            fe_on = self._fe_since is not None
            reached, b12, b13 = m.status_bits(fe_on)
        elif self.state is sm.State.QUICK_STOP_ACTIVE:
            reached = axis.k >= self._qs_end
        word = sm.statusword(self.state, target_reached=reached, op12=b12, op13=b13,
                             internal_limit=m.internal_limit and
                             self.state is sm.State.OPERATION_ENABLED,
                             warning=self._hb_lost)
        self._put(0x6041, 0, word)
        if word != self._last_status:
            self._last_status = word
            self._pending_tpdo.update(n for n, p in self._tpdo.items()
                                      if not p.synchronous and
                                      any(e[0] in (0x6041, 0x6061) for e in p.mapping))
            self._flush_tpdos()

    def _reload_pdos(self) -> None:
        self._tpdo = {n: read_pdo(self.node, n, transmit=True) for n in range(1, 5)}
        old = self._rpdo
        self._rpdo = {n: read_pdo(self.node, n, transmit=False) for n in range(1, 5)}
        if self.network is None:
            return
        for p in old.values():
            callbacks = self.network.subscribers.get(p.cob_id, [])
            if self._on_rpdo in callbacks:
                self.network.unsubscribe(p.cob_id, self._on_rpdo)
        for p in self._rpdo.values():
            if p.valid:
                self.network.subscribe(p.cob_id, self._on_rpdo)

    def _flush_tpdos(self, now: float | None = None) -> None:
        if self.nmt_state != "OPERATIONAL" or self.network is None:
            return
        now = time.monotonic() if now is None else now
        for n in sorted(self._pending_tpdo):
            p = self._tpdo[n]
            if not p.valid:
                self._pending_tpdo.discard(n)
                continue
            last = self._last_sent.get(n, (-math.inf, b""))[0]
            if now - last >= p.inhibit_s:
                self._transmit(p, now)
                self._pending_tpdo.discard(n)

    def _transmit(self, p: Pdo, now: float) -> None:
        data = pack(self.node, p)
        self._last_sent[p.number] = (now, data)
        self._send(p.cob_id, data)

    # ---------------------------------------------------------------- bus handlers
    def _after_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self.lock:
            if len(data) < 2 or data[1] not in (0, self.node_id):
                return
            if data[0] in (0x81, 0x82):  # reset node / communication: boot again
                self._boot()
            elif data[0] == 0x01:  # started: every event TPDO once
                self._pending_tpdo.update(n for n, p in self._tpdo.items() if not p.synchronous)
                self._flush_tpdos()

    def _on_rpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self.lock:
            if self.nmt_state != "OPERATIONAL":
                return
            for n, p in self._rpdo.items():
                if p.valid and p.cob_id == can_id:
                    if p.synchronous:
                        self._latched_rpdo[n] = bytes(data)
                    else:
                        self._apply_rpdo(p, bytes(data))

    def _apply_rpdo(self, p: Pdo, data: bytes) -> None:
        for index, sub, raw in unpack(p, data):
            try:
                self.node.set_data(index, sub, raw)
            except SdoAbortedError as exc:
                logger.info("RPDO%d write 0x%04X:%d refused: %s", p.number, index, sub, exc)

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if not self.sync_clock:
            # real time: the values sampled at the SYNC go out first, without waiting for
            # the physics slice in progress (the data store is updated whole objects at once)
            self._sync_tpdos()
        with self.lock:
            latched, self._latched_rpdo = self._latched_rpdo, {}
            for n, payload in sorted(latched.items()):
                self._apply_rpdo(self._rpdo[n], payload)
            self.inputs.append(["s"])
            self._sync_step()
            if self.sync_clock:  # lockstep: the answer carries this SYNC's physics
                self._sync_tpdos()

    def _sync_tpdos(self) -> None:
        if self.nmt_state != "OPERATIONAL":
            return
        now = time.monotonic()
        count = self.syncs + (0 if self.sync_clock else 1)
        for p in list(self._tpdo.values()):
            if p.valid and p.synchronous and count % max(1, p.transmission) == 0:
                self._transmit(p, now)

    def _sync_step(self) -> None:
        """One SYNC's effect on the axis (shared by the bus and the replay)."""
        self.syncs += 1
        if self.state is sm.State.OPERATION_ENABLED and self.motion.mode in ob.CYCLIC:
            self.motion.sync_target(self._inputs())
        if self.sync_clock:
            self.axis.advance(round(self.cycle_s / self.axis.period))
        self._supervise()
        self._refresh()

    def _on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self.lock:
            self._hb_seen = time.monotonic()
            self._hb_lost = False

    # ---------------------------------------------------------------- ticker
    def _tick_loop(self) -> None:
        t0 = time.monotonic()
        k0 = self.axis.k
        while not self._stop.wait(TICK_S):
            now = time.monotonic()
            with self.lock:  # the timed duties first: the physics must not delay them
                self._heartbeat_check(now)
                self._heartbeat_producer(now)
                self._event_timers(now)
                if self._refreshed != (self.axis.k, self._hb_lost):
                    # only when something changed: a refresh costs ~25 us of CPU here and
                    # tens of times more under software emulation (the CI VM), where one
                    # per 1 ms tick kept the lock and the SDO server waited behind it
                    self._refresh()
                self._flush_tpdos(now)
            if self.sync_clock:
                continue
            due = k0 + int((now - t0) / self.axis.period)
            behind = due - self.axis.k
            if behind * self.axis.period > MAX_CATCH_UP_S:  # a stalled host: skip ahead
                self.late_ticks += 1
                k0 -= behind - int(MAX_CATCH_UP_S / self.axis.period)
                due = k0 + int((now - t0) / self.axis.period)
            budget = now + TICK_BUDGET_S
            while self.axis.k < due and time.monotonic() < budget and not self._stop.is_set():
                with self.lock:  # in slices: SDO and PDO handlers get in between
                    self.axis.advance(min(SLICE_STEPS, due - self.axis.k))
                    self._supervise()
                time.sleep(0)  # let a waiting handler take the lock

    def _heartbeat_check(self, now: float) -> None:
        word = int(self.get(0x1016, 1))
        limit = (word & 0xFFFF) * 1e-3
        if limit <= 0 or self._hb_seen is None or self._hb_lost:
            return
        if now - self._hb_seen > limit:
            self._hb_lost = True
            self.heartbeat_lost()

    def heartbeat_lost(self) -> None:
        """The master's heartbeat stopped: EMCY 0x8130 and 0x6007's reaction."""
        self.inputs.append(["f", ob.EMCY_HEARTBEAT])
        self._connection_lost()

    def _connection_lost(self) -> None:
        option = self.get(0x6007)
        code = ob.EMCY_HEARTBEAT
        if option == 1:
            self.raise_fault(code, "master heartbeat lost")
            return
        register = ob.ERROR_REGISTER[code]
        self._send(0x80 + self.node_id, code.to_bytes(2, "little") + bytes([register, 0, 0,
                                                                           0, 0, 0]))
        self.emcy.append({"t_s": self.axis.t, "code": code, "register": register,
                          "cause": "master heartbeat lost"})
        if option == 2 and self.state in sm.RUNNING:
            self.axis.disable()
            self._go(sm.State.SWITCH_ON_DISABLED, "heartbeat lost: disable voltage (6007 = 2)")
        elif option == 3 and self.state is sm.State.OPERATION_ENABLED:
            self._enter(sm.State.QUICK_STOP_ACTIVE, "heartbeat lost: quick stop (6007 = 3)")

    def _event_timers(self, now: float) -> None:
        if self.nmt_state != "OPERATIONAL":
            return
        for n, p in self._tpdo.items():
            if p.valid and not p.synchronous and p.event_s > 0:
                last = self._last_sent.get(n, (-math.inf, b""))[0]
                if now - last >= p.event_s:
                    self._pending_tpdo.add(n)

    # ---------------------------------------------------------------- replay
    def replay(self, inputs: list[list[Any]]) -> None:
        """Feed a run's record back (no bus): writes, SYNCs and faults in their order."""
        with self.lock:
            self._go(sm.State.SWITCH_ON_DISABLED, "initialised")
            for entry in inputs:
                if entry[0] == "w":
                    self.node.set_data(int(entry[1]), int(entry[2]), bytes.fromhex(entry[3]))
                elif entry[0] == "s":
                    self.inputs.append(["s"])
                    self._sync_step()
                elif entry[0] == "f":
                    self.inputs.append(["f", int(entry[1])])
                    self._connection_lost()

    def report(self) -> dict[str, Any]:
        """``canopen.json``: node, state, transitions, EMCY frames, SYNCs, mode."""
        return {"node_id": self.node_id, "sync_clock": self.sync_clock,
                "state": self.state.name, "nmt_state": self.nmt_state,
                "mode": self.motion.mode, "syncs": self.syncs, "steps": self.axis.k,
                "transitions": self.transitions, "emcy": self.emcy,
                "rated_torque_mNm": self.rated_torque, "late_ticks": self.late_ticks}
