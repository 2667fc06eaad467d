"""Content checks a receiver applies before a frame's E2E counter: frames of another sender.

A replayed or forged frame carries a valid CRC and, one time in 256, the very counter the
receiver expects next: E2E alone takes it. What such a frame cannot copy is the physics
of *now*. :class:`EncoderWindow` takes a measurement only if its encoder count is one
the shaft can have reached: within what twice the trip torque over the inertia allows
around the constant-speed extrapolation of the last two measurements (the paper drive:
±8 of 65536 counts), so a replayed measurement of even a few periods earlier in the
same cycle is not taken.

Used by the firmware node of a run without a fault schedule (a scheduled encoder glitch
is the point of its run and must reach the firmware).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from firmware_model.signals import Measurement

if TYPE_CHECKING:
    from hil.link.frames import DecodedFrame


class EncoderWindow:
    """Takes a measurement only if its encoder count is one the shaft can have reached.

    Two bounds, from the physics of the drive: before two measurements are taken, the
    count may move by at most ``omega_max`` for the periods since the last one; after,
    it must lie within what ``alpha_max`` allows around the constant-speed extrapolation
    of the last two (``alpha_max * (n T_s)^2``, n the periods since the last one, plus 8
    counts: the three readings' quantisation adds up to 2, the rest is margin, as a
    legitimate measurement refused would cost a lockstep run its step).

    Parameters
    ----------
    omega_max : float
        Fastest mechanical speed, rad/s (``[safety] omega_trip``; twice it is allowed).
    alpha_max : float
        Largest mechanical acceleration, rad/s^2 (e.g. trip torque over inertia; twice
        it is allowed).
    period_s : float
        The control period, s.
    counts : int
        Encoder counts per turn.
    max_delta : int
        Periods a taken measurement may follow the last one by (``e2e_max_delta_counter``).

    Examples
    --------
    >>> w = EncoderWindow(100.0, 1e5, 25e-6, 65536, 4)
    >>> w.taken(Measurement(0, 0, 0, 65530))
    >>> w.fits(Measurement(1, 0, 0, 20)), w.fits(Measurement(1, 0, 0, 30000))
    (True, False)
    >>> w.taken(Measurement(1, 0, 0, 10))  # 16 counts per period
    >>> [w.fits(Measurement(2, 0, 0, c)) for c in (26, 33, 60)]
    [True, True, False]
    """

    __slots__ = ("_acc", "_omega", "counts", "last", "max_delta", "prev", "speed")

    def __init__(self, omega_max: float, alpha_max: float, period_s: float,
                 counts: int, max_delta: int) -> None:
        if not (omega_max > 0.0 and alpha_max > 0.0 and period_s > 0.0 and counts >= 4
                and max_delta >= 1):
            raise ValueError("EncoderWindow needs omega_max, alpha_max, period_s > 0, "
                             "counts >= 4 and max_delta >= 1")
        per_rad = counts / (2.0 * math.pi)
        self._omega = 2.0 * omega_max * period_s * per_rad  # counts per period
        self._acc = 2.0 * alpha_max * period_s**2 * per_rad  # counts per period^2
        self.counts = counts
        self.max_delta = max_delta
        self.last: tuple[int, int] | None = None  # (counter, count) of the last taken
        self.speed: float | None = None  # counts per period between the last two

    def taken(self, meas: Measurement) -> None:
        """The receiver took ``meas``: the next window is around it."""
        if self.last is not None:
            n = (meas.counter - self.last[0]) & 0xFF or 1
            self.speed = self._step(meas.encoder_count, self.last[1]) / n
        self.last = (meas.counter, meas.encoder_count)

    def _step(self, count: int, ref: float) -> float:
        half = self.counts / 2
        return (count - ref + half) % self.counts - half

    def fits(self, meas: Measurement) -> bool:
        """True when ``meas`` is reachable (always before the first one, and for a frame
        whose counter the E2E check rejects anyway)."""
        if self.last is None:
            return True
        n = (meas.counter - self.last[0]) & 0xFF
        if not 1 <= n <= self.max_delta:
            return True
        if self.speed is None:
            return abs(self._step(meas.encoder_count, self.last[1])) <= n * self._omega + 8
        predicted = self.last[1] + self.speed * n
        return abs(self._step(meas.encoder_count, predicted)) <= self._acc * n * n + 8

    def check(self, frame: DecodedFrame) -> bool:
        """:meth:`fits` for a decoded frame (others pass), for ``FrameReceiver.plausible``."""
        payload = frame.payload
        return not isinstance(payload, Measurement) or self.fits(payload)
