"""Link feasibility of a bench setup: frame budget per control period, bus load, verdict.

This is what ``hil check`` prints and what a bench may call before it opens a bus. Rules
(docs/design/spec.md §3 "Physics of the link"):

* **lockstep on a virtual bus** is never refused (no deadlines, no bit timing);
* **lockstep on a physical bus** is refused only for a bus that cannot carry the frames
  at all; otherwise the figures say how fast a lockstep step can go;
* **real time on a physical bus** is refused when one measurement + one command (worst-case
  stuffing, each possibly blocked once by a background frame) does not fit in the wall
  period ``control_period * time_scale``, or the bus load exceeds 100 %;
* **real time on a virtual bus** has no bit timing: it is refused only when the wall period
  is below the transport's minimum measured round trip (notes/transport.md) and warned
  about when it is below the p99.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from hil.link.bus import is_virtual
from hil.link.wire import CLASSIC_MAX_BITRATE, BitTiming, ControlBudget, Traffic, control_budget

if TYPE_CHECKING:
    from collections.abc import Mapping

    from hil.link.codec import Codec

DEFAULT_PHYSICAL_BITRATE = 500_000
"""Assumed when a physical bus config gives no bitrate (python-can's usual default)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class TransportLatency:
    """Measured round trip of a virtual transport (s): min, median, p99."""

    minimum: float
    median: float
    p99: float
    source: str


VIRTUAL_LATENCY: Mapping[str, TransportLatency] = {
    "remote": TransportLatency(
        minimum=163e-6, median=300e-6, p99=1570e-6, source="notes/transport.md (remote hub)"
    ),
}
"""Round trips measured on this machine kind, per python-can interface."""


def background_traffic(
    codec: Codec,
    *,
    telemetry_rate_hz: float = 1000.0,
    truth_rate_hz: float = 1000.0,
    heartbeat_rate_hz: float = 10.0,
) -> tuple[Traffic, ...]:
    """Periodic frames besides the control loop: heartbeats, telemetry, ground truth.

    Lengths come from the codec's DBC. A rate of 0 drops the stream.
    """
    rates = {
        "PlantHeartbeat": heartbeat_rate_hz,
        "FirmwareHeartbeat": heartbeat_rate_hz,
        "FirmwareTelemetryPosition": telemetry_rate_hz,
        "FirmwareTelemetrySpeed": telemetry_rate_hz,
        "FirmwareTelemetryStep": telemetry_rate_hz,
        "PlantTruthPosition": truth_rate_hz,
        "PlantTruthCurrent": truth_rate_hz,
    }
    return tuple(
        Traffic(name=name, payload_bytes=codec.lengths[name], rate_hz=rate)
        for name, rate in rates.items()
        if rate > 0.0
    )


@dataclass(frozen=True, slots=True, kw_only=True)
class LinkCheck:
    """Verdict and figures of :func:`check_link`.

    ``budget`` is computed for ``timing`` (the configured bit rate, or an assumed one) at
    the wall period (real time) or the control period (lockstep, for reference).
    ``achievable_period`` is the smallest wall period that fits (s), and
    ``min_time_scale`` that period divided by the control period.
    """

    realtime: bool
    virtual: bool
    interface: str
    channel: str | None
    control_period: float
    time_scale: float
    wall_period: float | None
    timing: BitTiming | None
    budget: ControlBudget | None
    achievable_period: float | None
    min_time_scale: float | None
    refused: bool
    reasons: tuple[str, ...]
    notes: tuple[str, ...]


def check_link(
    *,
    realtime: bool,
    interface: str,
    channel: str | None,
    bitrate: int | None,
    fd: bool,
    data_bitrate: int | None,
    control_period: float,
    time_scale: float = 1.0,
    measurement_bytes: int = 8,
    command_bytes: int = 5,
    background: tuple[Traffic, ...] = (),
    virtual: bool | None = None,
) -> LinkCheck:
    """Decide whether a bench setup fits its link (see the module rules).

    Parameters
    ----------
    realtime : bool
        Real-time mode (False: lockstep).
    interface, channel : str, str or None
        The bus (``auto`` counts as virtual: vcan0 or the embedded hub).
    bitrate, fd, data_bitrate :
        Bit timing (bit/s); ``bitrate`` None on a physical bus assumes 500 kbit/s.
    control_period : float
        T_s (MPC) or the PWM period (FOC), s.
    time_scale : float
        Real-time stretch: the wall period is ``control_period * time_scale``.
    measurement_bytes, command_bytes : int
        Payload lengths of the control frames (from the DBC).
    background : tuple of Traffic
        Other periodic frames (see :func:`background_traffic`).
    virtual : bool, optional
        Override the virtual/physical classification.

    Examples
    --------
    >>> c = check_link(realtime=True, interface="pcan", channel="PCAN_USBBUS1",
    ...                bitrate=1_000_000, fd=False, data_bitrate=None,
    ...                control_period=25e-6, time_scale=1.0)
    >>> c.refused, round(c.achievable_period * 1e6)
    (True, 240)
    """
    if not control_period > 0.0 or not time_scale > 0.0:
        raise ValueError("control_period and time_scale must be > 0")
    virt = (interface == "auto" or is_virtual(interface, channel)) if virtual is None else virtual
    reasons: list[str] = []
    notes: list[str] = []
    wall = control_period * time_scale if realtime else None

    timing: BitTiming | None = None
    rate = bitrate
    if rate is None and not virt:
        rate = DEFAULT_PHYSICAL_BITRATE
        notes.append(f"no bitrate configured: assuming {rate // 1000} kbit/s")
    if rate is not None:
        try:
            timing = BitTiming(bitrate=rate, fd=fd, data_bitrate=data_bitrate if fd else None)
        except ValueError as exc:
            reasons.append(f"bad bit timing: {exc}")
        if timing is not None and rate > CLASSIC_MAX_BITRATE and not virt:
            reasons.append(f"nominal bitrate {rate} bit/s exceeds the CAN maximum of 1 Mbit/s")
    budget: ControlBudget | None = None
    achievable: float | None = None
    if timing is not None:
        try:
            budget = control_budget(
                wall if wall is not None else control_period,
                timing,
                measurement_bytes=measurement_bytes,
                command_bytes=command_bytes,
                background=background,
            )
        except ValueError as exc:
            reasons.append(f"frames do not fit the bus: {exc}")
        if budget is not None:
            achievable = budget.min_period
            if virt:
                notes.append(
                    f"virtual bus: no bit timing; figures show {timing.describe()} for reference"
                )

    if realtime and wall is not None:
        if not virt and budget is not None:
            if budget.background.load_worst >= 1.0:
                reasons.append(
                    f"background frames alone load the bus to "
                    f"{budget.background.load_worst:.0%} (worst case): lower the telemetry/"
                    "truth rates"
                )
            elif not budget.fits:
                reasons.append(
                    f"a measurement + command round trip needs up to "
                    f"{budget.round_trip_worst * 1e6:.1f} µs and the bus load would be "
                    f"{budget.load_worst:.0%}, but the wall period is {wall * 1e6:.1f} µs; "
                    f"achievable period on {timing.describe() if timing else 'this bus'}: "
                    f"{budget.min_period * 1e6:.1f} µs (time_scale >= "
                    f"{budget.min_period / control_period:.2f})"
                )
        if virt:
            latency = VIRTUAL_LATENCY.get(interface if interface != "auto" else "remote")
            if latency is not None:
                achievable = latency.minimum
                if wall < latency.minimum:
                    reasons.append(
                        f"wall period {wall * 1e6:.1f} µs is below the minimum round trip "
                        f"{latency.minimum * 1e6:.0f} µs of {interface} ({latency.source}); "
                        f"achievable period >= {latency.minimum * 1e6:.0f} µs (time_scale >= "
                        f"{latency.minimum / control_period:.2f}), median needs "
                        f"{latency.median * 1e6:.0f} µs"
                    )
                elif wall < latency.p99:
                    notes.append(
                        f"wall period {wall * 1e6:.1f} µs is below the p99 round trip "
                        f"{latency.p99 * 1e6:.0f} µs of {interface}: expect deadline misses"
                    )
            else:
                notes.append("virtual bus: the limit is the OS scheduler, not bit timing")
    elif not realtime:
        if virt:
            notes.append("lockstep on a virtual bus: no deadlines, never refused")
        elif budget is not None:
            notes.append(
                f"lockstep: at least {budget.round_trip_best * 1e6:.1f}.."
                f"{budget.round_trip_worst * 1e6:.1f} µs of wire time per step "
                f"(<= {1.0 / budget.round_trip_best:.0f} steps/s, real-time factor "
                f"{budget.round_trip_best / control_period:.2f}..."
                f"{budget.round_trip_worst / control_period:.2f})"
            )
    return LinkCheck(
        realtime=realtime,
        virtual=virt,
        interface=interface,
        channel=channel,
        control_period=control_period,
        time_scale=time_scale,
        wall_period=wall,
        timing=timing,
        budget=budget,
        achievable_period=achievable,
        min_time_scale=None if achievable is None else achievable / control_period,
        refused=bool(reasons),
        reasons=tuple(reasons),
        notes=tuple(notes),
    )

