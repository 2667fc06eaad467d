"""Absolute-deadline pacing on a monotonic clock (no drift accumulation).

Tick k is due at ``t0 + k * period``. Waiting hands the time to a ``poll``
callback (the caller's bus receive with a timeout, so frames are taken and
time-stamped as they arrive) until ``spin`` seconds before the deadline, then
spins on the clock for the last stretch: a stock kernel wakes a sleeper
50-100 µs late, a spinning process is on time.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Callable


class Pacer:
    """Wall-clock ticks every ``period`` seconds.

    Parameters
    ----------
    period : float
        Tick period (wall s).
    spin : float
        Busy-wait margin before each deadline (s).
    clock : callable
        Monotonic clock in s (default ``time.perf_counter``).

    Examples
    --------
    >>> pacer = Pacer(0.001)
    >>> pacer.start()
    >>> late = pacer.wait(1, lambda timeout: None)
    >>> late >= 0.0
    True
    """

    def __init__(self, period: float, *, spin: float = 300e-6,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        if not period > 0.0:
            raise ValueError(f"period must be > 0, got {period!r}")
        self.period = period
        self.spin = spin
        self.clock = clock
        self.t0 = 0.0

    def start(self, t0: float | None = None) -> None:
        """Fix tick 0 at ``t0`` (default: now)."""
        self.t0 = self.clock() if t0 is None else t0

    def deadline(self, k: int) -> float:
        """When tick ``k`` is due (clock s)."""
        return self.t0 + k * self.period

    def wait(self, k: int, poll: Callable[[float], None]) -> float:
        """Wait for tick ``k``, polling meanwhile; return its lateness (s, >= 0).

        ``poll(timeout)`` is called with the time left minus the spin margin while
        that is positive, and with 0 while spinning.
        """
        due = self.t0 + k * self.period
        clock = self.clock
        while True:
            now = clock()
            left = due - now
            if left <= 0.0:
                return now - due
            if left > self.spin:
                poll(left - self.spin)
            else:
                poll(0.0)
