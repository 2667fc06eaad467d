"""What the dashboard knows: received frames folded into a :class:`DashboardSnapshot`.

:class:`DashboardState` decodes every frame through a
:class:`~hil.link.receiver.FrameReceiver` (so losses, duplicates and corrupt frames are
counted exactly as a node counts them) and keeps, per signal, the latest value and the
dashboard-clock time it arrived; :meth:`DashboardState.snapshot` turns that into ages, so
a value that stopped arriving is shown stale instead of current.

Two clocks:

* the injected ``clock`` (default :func:`time.monotonic`) stamps arrivals for ages, frame
  rates, the switching rate and trend sampling;
* the message's own ``timestamp`` (the receive time the interface reports) is used for
  the bus timing: measurement inter-arrival period and measurement -> command latency
  (matched by the echoed measurement counter).

Tracking errors pair the plant's ground truth and the firmware's telemetry by the
measurement counter both carry (truth and telemetry groups are sent for the same step),
so an error is never computed between values of different control steps; only when no
pair has been found for ``stale_after`` does it fall back to the latest values, flagged
``tracking_paired = False``.

Not thread-safe: one thread owns a state (the dashboard's render thread).
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import TYPE_CHECKING

import numpy as np

from firmware_model.signals import DUTY_CODE_MAX, GateCommand, Measurement, PwmCommand
from hil.dashboard.snapshot import (
    TREND_KEYS,
    CommandKind,
    DashboardSnapshot,
    FrameRow,
    NodeStatus,
    Reading,
    WindowStats,
)
from hil.link.frames import (
    BenchCommand,
    BenchControl,
    Heartbeat,
    NodeRole,
    TelemetryPosition,
    TelemetrySpeed,
    TelemetryStep,
    TruthCurrent,
    TruthPosition,
)
from hil.link.receiver import FrameReceiver
from hil.link.wire import BitTiming, frame_time

if TYPE_CHECKING:
    from collections.abc import Callable

    import can

    from hil.link.codec import Codec

MAX_UNKNOWN_IDS = 32
"""Foreign identifiers tracked individually in the frame table (more are only counted)."""


class _Latest:
    """Latest value and its arrival time (dashboard clock)."""

    __slots__ = ("t", "value")

    def __init__(self) -> None:
        self.value = math.nan
        self.t = -math.inf

    def set(self, value: float, now: float) -> None:
        self.value = value
        self.t = now

    def reading(self, now: float, stale_after: float) -> Reading:
        if math.isinf(self.t):
            return Reading()
        age = max(0.0, now - self.t)
        return Reading(self.value, age, age > stale_after)


class _Window:
    """Rolling window of samples with order statistics."""

    __slots__ = ("samples", "t", "total")

    def __init__(self, maxlen: int) -> None:
        self.samples: deque[float] = deque(maxlen=maxlen)
        self.t = -math.inf
        self.total = 0

    def add(self, value: float, now: float) -> None:
        self.samples.append(value)
        self.t = now
        self.total += 1

    def clear(self) -> None:
        self.samples.clear()
        self.t = -math.inf
        self.total = 0

    def stats(self, now: float, stale_after: float) -> WindowStats:
        if not self.samples:
            return WindowStats(total=self.total)
        data = np.fromiter(self.samples, dtype=np.float64, count=len(self.samples))
        p50, p99 = np.percentile(data, (50.0, 99.0))
        age = max(0.0, now - self.t)
        return WindowStats(
            count=int(data.size), total=self.total, min=float(data.min()), p50=float(p50),
            p99=float(p99), max=float(data.max()), mean=float(data.mean()),
            std=float(data.std()), age=age, stale=age > stale_after)


class _IdStats:
    """Arrivals of one CAN identifier."""

    __slots__ = ("arrivals", "count", "first", "last", "name", "wire_best", "wire_worst")

    def __init__(self, name: str) -> None:
        self.name = name
        self.arrivals: deque[float] = deque(maxlen=200_000)
        self.count = 0
        self.first = math.inf
        self.last = -math.inf
        self.wire_best = math.nan
        self.wire_worst = math.nan


def _popcount3(x: int) -> int:
    return (x & 1) + ((x >> 1) & 1) + ((x >> 2) & 1)


class DashboardState:
    """Fold received CAN messages into the dashboard's view of the bench.

    Parameters
    ----------
    codec : Codec
        The project's DBC codec for the watched node id.
    clock : Callable[[], float]
        Dashboard clock in s (default :func:`time.monotonic`); stamps arrivals.
    stale_after : float
        Seconds after which a value is shown stale (default 1.0).
    timing : BitTiming, optional
        The bus bit rates, for the bus-load estimate; None for a virtual bus (no bit
        timing: load shown "n/a (virtual)").
    control_period : float, optional
        The firmware's control period T_s in s (from the bench config), for the
        switching frequency in simulated time.
    nominal_period : float, optional
        Expected wall-clock measurement period in s (real time: T_s * time_scale), for
        the period error; None in lockstep.
    title : str
        Shown in the header.
    window : int
        Samples kept for latency, period and compute-time statistics.
    rate_window : float
        Seconds over which frame and switching rates are counted.
    trend_period, trend_points : float, int
        Sparkline sampling: at most one point per ``trend_period`` s, ``trend_points`` kept.
    resync_after : float
        A counted stream silent for longer than this (s) starts a new sequence when it
        comes back (a restarted node or a new run), so the restart of its counter is not
        counted as lost frames. A ``BenchControl`` frame (START, STOP, RESET, ...) resyncs
        every stream at once.

    Examples
    --------
    >>> import can
    >>> from hil.link.codec import Codec
    >>> codec = Codec()
    >>> t = [0.0]
    >>> state = DashboardState(codec, clock=lambda: t[0])
    >>> fid, data = codec.encode_measurement(Measurement(1, 64, -32, 0))
    >>> state.feed(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    >>> snap = state.snapshot()
    >>> snap.i_a.value, snap.i_b.value, snap.i_a.stale
    (2.0, -1.0, False)
    >>> t[0] = 2.0
    >>> state.snapshot().i_a.stale
    True
    """

    def __init__(
        self,
        codec: Codec,
        *,
        clock: Callable[[], float] = time.monotonic,
        stale_after: float = 1.0,
        timing: BitTiming | None = None,
        control_period: float | None = None,
        nominal_period: float | None = None,
        title: str = "",
        window: int = 4096,
        rate_window: float = 1.0,
        trend_period: float = 0.1,
        trend_points: int = 60,
        resync_after: float = 2.0,
    ) -> None:
        if stale_after <= 0.0 or rate_window <= 0.0 or window < 1:
            raise ValueError("stale_after, rate_window and window must be positive")
        self.codec = codec
        # the scales the codec read off the DBC (A per ADC code) and the firmware's duty code
        # full scale: the dashboard owns none of its own
        self._adc_lsb = codec.sensor_layout.adc_lsb
        self.clock = clock
        self.stale_after = stale_after
        self.timing = timing
        self.control_period = control_period
        self.nominal_period = nominal_period
        self.title = title
        self.rate_window = rate_window
        self.trend_period = trend_period
        self.resync_after = resync_after
        self._window = window
        ids = codec.frame_ids
        self._id_meas = ids["Measurement"]
        self._id_gate = ids["GateCommand"]
        self._id_pwm = ids["PwmCommand"]
        self._hash = codec.layout_hash & 0xFFFF
        self._started = clock()
        self._values: dict[str, _Latest] = {
            name: _Latest() for name in (
                "theta", "theta_ref", "theta_hat", "theta_error", "omega", "omega_ref",
                "omega_hat", "omega_error", "alpha_ref", "t_load", "t_load_hat",
                "t_load_error", "i_d", "i_q", "i_a", "i_b", "i_c", "compute_us", "cost")
        }
        self._trends: dict[str, deque[float]] = {
            k: deque(maxlen=trend_points) for k in TREND_KEYS}
        self._trend_t: dict[str, float] = dict.fromkeys(TREND_KEYS, -math.inf)
        self._heartbeats: dict[NodeRole, tuple[Heartbeat, float, int]] = {}
        self._control: tuple[BenchCommand, float] | None = None
        self._command_kind = CommandKind.NONE
        self._vector: int | None = None
        self._duties: tuple[float, float, float] | None = None
        self._command_t = -math.inf
        self._truth_pos: TruthPosition | None = None
        self._truth: deque[tuple[int, TruthPosition, TruthCurrent]] = deque(maxlen=8)
        self._tel_pos: TelemetryPosition | None = None
        self._tel_spd: TelemetrySpeed | None = None
        self._tel: deque[tuple[int, TelemetryPosition, TelemetrySpeed]] = deque(maxlen=8)
        self._paired_t = -math.inf
        self._paired = False
        self._reset_counters()

    # ----------------------------------------------------------------- feeding
    def _reset_counters(self) -> None:
        self.receiver = FrameReceiver(self.codec)
        self._ids: dict[int, _IdStats] = {}
        self._foreign = 0
        self._latency = _Window(self._window)
        self._period = _Window(self._window)
        self._compute = _Window(self._window)
        self._meas_ts = [math.nan] * 256
        self._last_meas_ts = math.nan
        self._last_meas_counter = -1
        self._answered = 0
        self._late = 0
        self._switch: deque[tuple[float, int]] = deque(maxlen=200_000)
        self._switch_first = math.inf
        self._last_gate_vector: int | None = None

    def _new_run(self) -> None:
        """A run ended or starts (BenchControl): counters of the next frames start afresh,
        and no latency or period is measured across the boundary."""
        self.receiver.resync()
        self._meas_ts = [math.nan] * 256
        self._last_meas_ts = math.nan
        self._last_gate_vector = None

    def reset_stats(self) -> None:
        """Zero the counters and statistics (losses, rates, latency, period, compute time,
        switching); the latest values, heartbeats and trends are kept."""
        self._reset_counters()

    def feed(self, msg: can.Message, now: float | None = None) -> None:
        """Take one received message (``now``: its arrival on the dashboard clock,
        default ``clock()``). Bad frames are counted by the receiver and skipped."""
        now = self.clock() if now is None else now
        self._count_id(msg, now)
        frame = self.receiver.handle_message(msg)
        if frame is None:
            return
        ts = msg.timestamp or now
        payload = frame.payload
        if isinstance(payload, Measurement):
            self._on_measurement(payload, ts, now)
        elif isinstance(payload, GateCommand):
            self._on_gate(payload, ts, now)
        elif isinstance(payload, PwmCommand):
            self._on_pwm(payload, ts, now)
        elif isinstance(payload, TruthPosition):
            self._truth_pos = payload
            self._set("theta", payload.theta, now)
            self._set("omega", payload.omega, now)
            self._set("t_load", payload.t_load, now)
        elif isinstance(payload, TruthCurrent):
            self._on_truth_current(payload, now)
        elif isinstance(payload, TelemetryPosition):
            self._tel_pos = payload
            self._set("theta_ref", payload.theta_ref, now)
            self._set("theta_hat", payload.theta_hat, now)
        elif isinstance(payload, TelemetrySpeed):
            self._tel_spd = payload
            self._set("omega_ref", payload.omega_ref, now)
            self._set("omega_hat", payload.omega_hat, now)
            self._set("alpha_ref", payload.alpha_ref, now)
            if not math.isnan(payload.t_load_hat):
                self._set("t_load_hat", payload.t_load_hat, now)
        elif isinstance(payload, TelemetryStep):
            self._on_step(payload, now)
        elif isinstance(payload, Heartbeat):
            old = self._heartbeats.get(payload.role)
            self._heartbeats[payload.role] = (payload, now, 1 if old is None else old[2] + 1)
        elif isinstance(payload, BenchControl):
            self._control = (payload.command, now)
            if payload.command is not BenchCommand.NOP:
                self._new_run()

    def _count_id(self, msg: can.Message, now: float) -> None:
        if msg.is_error_frame:
            return  # counted by the receiver
        fid = int(msg.arbitration_id)
        stats = self._ids.get(fid)
        if stats is not None and now - stats.last > self.resync_after:
            seq = self.receiver.sequences.get(stats.name)
            if seq is not None:
                seq.resync()  # a stream back after a silence: a new run, not losses
        if stats is None:
            name = self.codec.names.get(fid) if not msg.is_extended_id else None
            if name is None:
                self._foreign += 1
                if self._foreign > MAX_UNKNOWN_IDS:
                    return
                name = "?"
            stats = self._ids[fid] = _IdStats(name)
            stats.first = now
        if self.timing is not None and math.isnan(stats.wire_best):
            wire = frame_time(len(msg.data), self.timing, extended=bool(msg.is_extended_id))
            stats.wire_best, stats.wire_worst = wire.best, wire.worst
        stats.arrivals.append(now)
        stats.count += 1
        stats.last = now

    def _set(self, name: str, value: float, now: float) -> None:
        self._values[name].set(value, now)
        if name in self._trend_t:
            self._trend(name, value, now)

    def _trend(self, name: str, value: float, now: float) -> None:
        if now - self._trend_t[name] >= self.trend_period and math.isfinite(value):
            self._trends[name].append(value)
            self._trend_t[name] = now

    def _on_measurement(self, m: Measurement, ts: float, now: float) -> None:
        i_a, i_b = m.i_a_code * self._adc_lsb, m.i_b_code * self._adc_lsb
        self._set("i_a", i_a, now)
        self._set("i_b", i_b, now)
        self._set("i_c", -(i_a + i_b), now)
        if not math.isnan(self._last_meas_ts):
            self._period.add(ts - self._last_meas_ts, now)
        self._last_meas_ts = ts
        self._last_meas_counter = m.counter
        self._meas_ts[m.counter] = ts

    def _on_command(self, echo: int, ts: float, now: float) -> None:
        sent = self._meas_ts[echo & 0xFF]
        if not math.isnan(sent):
            self._meas_ts[echo & 0xFF] = math.nan  # one latency per measurement
            latency = ts - sent
            if 0.0 <= latency < 1.0:
                self._latency.add(latency, now)
                self._trend("latency", latency, now)
                self._answered += 1
                if echo & 0xFF != self._last_meas_counter:
                    self._late += 1  # the next measurement was already on the bus
        self._command_t = now

    def _on_gate(self, g: GateCommand, ts: float, now: float) -> None:
        self._on_command(g.counter, ts, now)
        self._command_kind = CommandKind.GATE
        self._duties = None
        prev = self._last_gate_vector
        if not self._switch:
            self._switch_first = min(self._switch_first, now)
        self._switch.append((now, 0 if prev is None else _popcount3(prev ^ g.vector)))
        self._last_gate_vector = self._vector = g.vector

    def _on_pwm(self, p: PwmCommand, ts: float, now: float) -> None:
        self._on_command(p.counter, ts, now)
        self._command_kind = CommandKind.PWM
        self._vector = None
        self._last_gate_vector = None
        self._duties = (p.duty_a_code / DUTY_CODE_MAX, p.duty_b_code / DUTY_CODE_MAX,
                        p.duty_c_code / DUTY_CODE_MAX)

    def _on_truth_current(self, c: TruthCurrent, now: float) -> None:
        self._set("i_d", c.i_d, now)
        self._set("i_q", c.i_q, now)
        if self._truth_pos is not None:
            self._truth.append((c.meas_counter, self._truth_pos, c))
            self._truth_pos = None
            self._pair(c.meas_counter, now)

    def _on_step(self, s: TelemetryStep, now: float) -> None:
        self._set("compute_us", s.compute_us, now)
        self._compute.add(s.compute_us, now)
        self._trend("compute", s.compute_us, now)
        if math.isfinite(s.cost):
            self._set("cost", s.cost, now)
        if self._tel_pos is not None and self._tel_spd is not None:
            self._tel.append((s.meas_counter, self._tel_pos, self._tel_spd))
            self._tel_pos = self._tel_spd = None
            self._pair(s.meas_counter, now)

    def _pair(self, counter: int, now: float) -> None:
        truth = next((t for t in reversed(self._truth) if t[0] == counter), None)
        tel = next((t for t in reversed(self._tel) if t[0] == counter), None)
        if truth is not None and tel is not None:
            self._paired, self._paired_t = True, now
            self._errors(truth[1], tel[1], tel[2], now)
        elif now - self._paired_t > self.stale_after and self._truth and self._tel:
            self._paired = False
            self._errors(self._truth[-1][1], self._tel[-1][1], self._tel[-1][2], now)

    def _errors(self, x: TruthPosition, p: TelemetryPosition, s: TelemetrySpeed,
                now: float) -> None:
        self._set("theta_error", p.theta_ref - x.theta, now)
        self._set("omega_error", s.omega_ref - x.omega, now)
        if not math.isnan(s.t_load_hat):
            self._values["t_load_error"].set(s.t_load_hat - x.t_load, now)

    # ----------------------------------------------------------------- snapshot
    def _rate(self, arrivals: deque[float], first: float, now: float) -> float:
        """Frames per second over the rate window: the mean interval between the frames
        in it while the stream keeps coming, count / window once it is overdue (so a
        stopped stream decays to 0); NaN for fewer than 2 frames in a young window."""
        horizon = now - self.rate_window
        while arrivals and arrivals[0] < horizon:
            arrivals.popleft()
        n = len(arrivals)
        if n >= 2:
            span = arrivals[-1] - arrivals[0]
            if span > 1e-9:
                interval = span / (n - 1)
                if now - arrivals[-1] <= 2.0 * interval:
                    return 1.0 / interval
        if now - first >= self.rate_window:
            return n / self.rate_window
        return math.nan

    def _switching(self, now: float) -> tuple[float, float]:
        """(leg commutations per wall second, commutations per command frame)."""
        horizon = now - self.rate_window
        sw = self._switch
        while sw and sw[0][0] < horizon:
            sw.popleft()
        if len(sw) < 2:
            return math.nan, math.nan
        total = sum(c for _, c in sw)
        if now - self._switch_first >= self.rate_window:
            return total / self.rate_window, total / len(sw)
        span = sw[-1][0] - sw[0][0]
        inner = total - sw[0][1]
        rate = inner / span if span > 1e-6 else math.nan
        return rate, inner / (len(sw) - 1)

    def snapshot(self) -> DashboardSnapshot:
        """Everything the renderer needs, with ages computed at ``clock()``."""
        now = self.clock()
        sa = self.stale_after
        v = {name: latest.reading(now, sa) for name, latest in self._values.items()}
        rows: list[FrameRow] = []
        load_best = load_worst = 0.0
        total_rate = 0.0
        for fid in sorted(self._ids):
            st = self._ids[fid]
            rate = self._rate(st.arrivals, st.first, now)
            load = None
            if self.timing is not None and math.isfinite(rate):
                load = rate * st.wire_worst
                load_worst += load
                load_best += rate * st.wire_best
            if math.isfinite(rate):
                total_rate += rate
            age = max(0.0, now - st.last)
            rows.append(FrameRow(name=st.name, frame_id=fid, count=st.count, rate_hz=rate,
                                 age=age, stale=age > sa, load=load))
        nodes = []
        for role in sorted(self._heartbeats, key=lambda r: r.value):
            hb, t, beats = self._heartbeats[role]
            age = max(0.0, now - t)
            nodes.append(NodeStatus(role=role, state=hb.state, faults=hb.faults,
                                    uptime=hb.uptime, dbc_ok=hb.dbc_hash == self._hash,
                                    age=age, stale=age > sa, beats=beats))
        rate, per_period = self._switching(now)
        f_sw = (per_period / (6.0 * self.control_period)
                if self.control_period and math.isfinite(per_period) else math.nan)
        cmd_age = max(0.0, now - self._command_t) if math.isfinite(self._command_t) else math.inf
        control, control_age = None, math.inf
        if self._control is not None:
            control, control_age = self._control[0].name, max(0.0, now - self._control[1])
        if self.timing is None:
            bus_desc = "n/a (virtual)"
            bus_load = bus_best = None
        else:
            bus_desc = self.timing.describe()
            bus_load, bus_best = load_worst, load_best
        return DashboardSnapshot(
            title=self.title, node_id=self.codec.node_id, time=now,
            elapsed=now - self._started, stale_after=sa,
            theta=v["theta"], theta_ref=v["theta_ref"], theta_hat=v["theta_hat"],
            theta_error=v["theta_error"], omega=v["omega"], omega_ref=v["omega_ref"],
            omega_hat=v["omega_hat"], omega_error=v["omega_error"], alpha_ref=v["alpha_ref"],
            t_load=v["t_load"], t_load_hat=v["t_load_hat"], t_load_error=v["t_load_error"],
            tracking_paired=self._paired, i_d=v["i_d"], i_q=v["i_q"], i_a=v["i_a"],
            i_b=v["i_b"], i_c=v["i_c"], command_kind=self._command_kind, vector=self._vector,
            duties=self._duties, command_age=cmd_age, command_stale=cmd_age > sa,
            switching_rate_hz=rate, commutations_per_period=per_period,
            switching_frequency_hz=f_sw, compute_us=v["compute_us"],
            compute=self._compute.stats(now, sa), cost=v["cost"],
            latency=self._latency.stats(now, sa), period=self._period.stats(now, sa),
            commands_answered=self._answered, commands_late=self._late,
            nominal_period=self.nominal_period, link=self.receiver.stats,
            frames=tuple(rows), frame_rate_hz=total_rate, bus_load=bus_load,
            bus_load_best=bus_best, bus_description=bus_desc, nodes=tuple(nodes),
            control=control, control_age=control_age,
            trends={k: tuple(d) for k, d in self._trends.items()},
        )
