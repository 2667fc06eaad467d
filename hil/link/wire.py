"""Wire time and bus load of CAN frames (ISO 11898-1: classic CAN and CAN FD).

Bit counts include SOF through the 3-bit intermission. Best case: no stuff bits. Worst
case: the maximum number of dynamic stuff bits, ``(n - 1) // 4`` over the ``n`` bits from
SOF to the end of the CRC (classic) or of the data field (FD; FD's stuff-count and CRC
fields carry fixed stuff bits, always counted). In CAN FD with bit-rate switching the
bits from ESI to the end of the CRC sequence run at the data bit rate, the rest at the
nominal rate (the CRC delimiter is counted at the nominal rate: conservative).

===================================  =====================  =====================
frame                                best                   worst
===================================  =====================  =====================
classic, 11-bit id, n data bytes     47 + 8n bits           + (33 + 8n) // 4
classic, 29-bit id, n data bytes     67 + 8n bits           + (53 + 8n) // 4
FD, 11-bit id: nominal / data phase  30 / 26 + 8n + fsb     + stuff
===================================  =====================  =====================

An 8-byte classic frame is 111..135 bits: 111..135 µs at 1 Mbit/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Sequence

FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
"""Payload lengths a CAN FD DLC can express."""
CLASSIC_MAX_BITRATE = 1_000_000


def fd_padded_length(payload_bytes: int) -> int:
    """Smallest CAN FD payload length >= ``payload_bytes`` (e.g. 9 -> 12).

    Raises
    ------
    ValueError
        Above 64 bytes.
    """
    for n in FD_LENGTHS:
        if n >= payload_bytes:
            return n
    raise ValueError(f"CAN FD payload is at most 64 bytes, got {payload_bytes}")


@dataclass(frozen=True, slots=True, kw_only=True)
class BitTiming:
    """Bus bit rates.

    ================  =====  =====================================================
    ``bitrate``       bit/s  nominal (arbitration) bit rate
    ``fd``            -      CAN FD frames
    ``data_bitrate``  bit/s  FD data-phase bit rate (bit-rate switch); None = no BRS
    ================  =====  =====================================================
    """

    bitrate: int
    fd: bool = False
    data_bitrate: int | None = None

    def __post_init__(self) -> None:
        if self.bitrate <= 0:
            raise ValueError(f"bitrate must be > 0, got {self.bitrate!r}")
        if self.data_bitrate is not None:
            if not self.fd:
                raise ValueError("data_bitrate needs fd = true")
            if self.data_bitrate < self.bitrate:
                raise ValueError(
                    f"data_bitrate {self.data_bitrate} is below the nominal bitrate {self.bitrate}"
                )

    @property
    def brs(self) -> bool:
        """True when the data phase runs faster than arbitration."""
        return self.fd and self.data_bitrate is not None and self.data_bitrate != self.bitrate

    def describe(self) -> str:
        """e.g. ``"CAN FD 1/5 Mbit/s"`` or ``"classic CAN 500 kbit/s"``."""
        if not self.fd:
            return f"classic CAN {_rate(self.bitrate)}"
        if self.brs:
            assert self.data_bitrate is not None
            return f"CAN FD {_rate(self.bitrate)} / {_rate(self.data_bitrate)} data"
        return f"CAN FD {_rate(self.bitrate)} (no bit-rate switch)"


def _rate(bps: int) -> str:
    if bps >= 1_000_000 and bps % 100_000 == 0:
        return f"{bps / 1e6:g} Mbit/s"
    return f"{bps / 1e3:g} kbit/s"


@dataclass(frozen=True, slots=True, kw_only=True)
class FrameBits:
    """Bit counts of one frame; ``*_nominal`` run at the nominal rate, ``*_data`` at the
    data rate (zero unless CAN FD with bit-rate switch)."""

    payload_bytes: int
    wire_bytes: int
    fd: bool
    extended: bool
    brs: bool
    fixed_nominal: int
    fixed_data: int
    stuff_max_nominal: int
    stuff_max_data: int

    @property
    def best(self) -> int:
        """Bits without stuff bits."""
        return self.fixed_nominal + self.fixed_data

    @property
    def worst(self) -> int:
        """Bits with the maximum of stuff bits."""
        return self.best + self.stuff_max_nominal + self.stuff_max_data


def frame_bits(
    payload_bytes: int, *, fd: bool = False, extended: bool = False, brs: bool = False
) -> FrameBits:
    """Count the bits of one data frame.

    Parameters
    ----------
    payload_bytes : int
        Data bytes (0..8 classic, 0..64 FD; FD lengths are padded up to a DLC length).
    fd, extended, brs :
        CAN FD frame, 29-bit identifier, bit-rate switch (FD only).

    Examples
    --------
    >>> b = frame_bits(8)
    >>> b.best, b.worst
    (111, 135)
    """
    if payload_bytes < 0:
        raise ValueError("payload_bytes must be >= 0")
    if not fd:
        if payload_bytes > 8:
            raise ValueError(f"classic CAN carries at most 8 bytes, got {payload_bytes}")
        header = 39 if extended else 19  # SOF + arbitration + control fields
        stuffable = header + 8 * payload_bytes + 15  # ... + CRC sequence
        fixed = stuffable + 1 + 2 + 7 + 3  # CRC delimiter, ACK slot + delimiter, EOF, IFS
        return FrameBits(
            payload_bytes=payload_bytes,
            wire_bytes=payload_bytes,
            fd=False,
            extended=extended,
            brs=False,
            fixed_nominal=fixed,
            fixed_data=0,
            stuff_max_nominal=(stuffable - 1) // 4,
            stuff_max_data=0,
        )
    n = fd_padded_length(payload_bytes)
    arbitration = 36 if extended else 17  # SOF .. BRS
    crc_len = 17 if n <= 16 else 21
    fixed_stuff = math.ceil((4 + crc_len) / 4)
    data_phase = 1 + 4 + 8 * n + 4 + crc_len + fixed_stuff  # ESI, DLC, data, SBC, CRC, FSB
    tail = 1 + 2 + 7 + 3  # CRC delimiter, ACK slot + delimiter, EOF, IFS
    stuff_total = (arbitration + 5 + 8 * n - 1) // 4
    stuff_arb = (arbitration - 1) // 4
    if brs:
        return FrameBits(
            payload_bytes=payload_bytes,
            wire_bytes=n,
            fd=True,
            extended=extended,
            brs=True,
            fixed_nominal=arbitration + tail,
            fixed_data=data_phase,
            stuff_max_nominal=stuff_arb,
            stuff_max_data=stuff_total - stuff_arb,
        )
    return FrameBits(
        payload_bytes=payload_bytes,
        wire_bytes=n,
        fd=True,
        extended=extended,
        brs=False,
        fixed_nominal=arbitration + data_phase + tail,
        fixed_data=0,
        stuff_max_nominal=stuff_total,
        stuff_max_data=0,
    )


@dataclass(frozen=True, slots=True, kw_only=True)
class FrameTime:
    """Wire time of one frame, s."""

    bits: FrameBits
    best: float
    worst: float


def frame_time(payload_bytes: int, timing: BitTiming, *, extended: bool = False) -> FrameTime:
    """Wire time of one frame on a bus with ``timing``.

    Examples
    --------
    >>> t = frame_time(8, BitTiming(bitrate=1_000_000))
    >>> round(t.best * 1e6), round(t.worst * 1e6)
    (111, 135)
    """
    bits = frame_bits(payload_bytes, fd=timing.fd, extended=extended, brs=timing.brs)
    nominal = 1.0 / timing.bitrate
    data = 1.0 / timing.data_bitrate if timing.brs and timing.data_bitrate else nominal
    best = bits.fixed_nominal * nominal + bits.fixed_data * data
    worst = best + bits.stuff_max_nominal * nominal + bits.stuff_max_data * data
    return FrameTime(bits=bits, best=best, worst=worst)


@dataclass(frozen=True, slots=True, kw_only=True)
class Traffic:
    """A periodic stream of frames: ``rate_hz`` frames per second of ``payload_bytes``."""

    name: str
    payload_bytes: int
    rate_hz: float
    extended: bool = False


@dataclass(frozen=True, slots=True, kw_only=True)
class StreamLoad:
    """One stream's share of bus time (fractions of 1)."""

    traffic: Traffic
    time: FrameTime
    load_best: float
    load_worst: float


@dataclass(frozen=True, slots=True, kw_only=True)
class BusLoad:
    """Bus load of a set of streams (fractions of 1; > 1 cannot be carried)."""

    timing: BitTiming
    streams: tuple[StreamLoad, ...]
    load_best: float
    load_worst: float


def bus_load(traffic: Sequence[Traffic], timing: BitTiming) -> BusLoad:
    """Sum the bus time of periodic streams.

    Examples
    --------
    >>> m = Traffic(name="m", payload_bytes=8, rate_hz=1000)
    >>> load = bus_load([m], BitTiming(bitrate=500_000))
    >>> round(load.load_best, 3), round(load.load_worst, 3)
    (0.222, 0.27)
    """
    streams = []
    for t in traffic:
        ft = frame_time(t.payload_bytes, timing, extended=t.extended)
        streams.append(
            StreamLoad(
                traffic=t, time=ft, load_best=ft.best * t.rate_hz, load_worst=ft.worst * t.rate_hz
            )
        )
    return BusLoad(
        timing=timing,
        streams=tuple(streams),
        load_best=sum(s.load_best for s in streams),
        load_worst=sum(s.load_worst for s in streams),
    )


@dataclass(frozen=True, slots=True, kw_only=True)
class ControlBudget:
    """Can one measurement + one command per control period be carried in time?

    ====================  =====  =========================================================
    ``period``            s      wall-clock control period (T_s * time_scale)
    ``measurement``       -      wire time of the measurement frame
    ``command``           -      wire time of the command frame
    ``blocking``          s      longest background frame (non-preemptive: may delay each
                                 control frame once), worst case
    ``round_trip_best``   s      measurement + command, no stuffing, idle bus
    ``round_trip_worst``  s      measurement + command, worst stuffing, + 2 * blocking
    ``background``        -      load of the periodic background streams
    ``load_best/worst``   1      total bus load (control frames + background)
    ``min_period``        s      smallest period that fits (inf if the background alone
                                 fills the bus)
    ``fits``              -      round_trip_worst <= period and load_worst <= 1
    ====================  =====  =========================================================

    Firmware compute time is not included.
    """

    period: float
    timing: BitTiming
    measurement: FrameTime
    command: FrameTime
    blocking: float
    round_trip_best: float
    round_trip_worst: float
    background: BusLoad
    load_best: float
    load_worst: float
    min_period: float
    fits: bool


def control_budget(
    period: float,
    timing: BitTiming,
    *,
    measurement_bytes: int = 8,
    command_bytes: int = 5,
    background: Sequence[Traffic] = (),
    extended: bool = False,
) -> ControlBudget:
    """Frame budget of one control period (one measurement and one command frame).

    Examples
    --------
    >>> b = control_budget(250e-6, BitTiming(bitrate=1_000_000), command_bytes=5)
    >>> round(b.round_trip_best * 1e6), round(b.round_trip_worst * 1e6), b.fits
    (198, 240, True)
    """
    if not period > 0.0:
        raise ValueError(f"period must be > 0, got {period!r}")
    meas = frame_time(measurement_bytes, timing, extended=extended)
    cmd = frame_time(command_bytes, timing, extended=extended)
    bg = bus_load(background, timing)
    blocking = max((s.time.worst for s in bg.streams), default=0.0)
    rt_best = meas.best + cmd.best
    rt_worst = meas.worst + cmd.worst + 2.0 * blocking
    load_best = rt_best / period + bg.load_best
    load_worst = (meas.worst + cmd.worst) / period + bg.load_worst
    free = 1.0 - bg.load_worst
    min_period = max(rt_worst, (meas.worst + cmd.worst) / free) if free > 0.0 else math.inf
    return ControlBudget(
        period=period,
        timing=timing,
        measurement=meas,
        command=cmd,
        blocking=blocking,
        round_trip_best=rt_best,
        round_trip_worst=rt_worst,
        background=bg,
        load_best=load_best,
        load_worst=load_worst,
        min_period=min_period,
        fits=rt_worst <= period and load_worst <= 1.0,
    )
