"""Absolute-deadline pacing on a monotonic clock (no drift accumulation).

Tick k is due at ``t0 + k * period``. Waiting hands the time to a ``poll``
callback (the caller's bus receive with a timeout, so frames are taken and
time-stamped as they arrive) until ``spin`` seconds before the deadline, then
spins on the clock for the last stretch: a stock kernel wakes a sleeper
50-100 µs late, a spinning process is on time.

With ``adaptive=True`` the spin margin follows the oversleep actually observed: every
poll that returns after the time it was given reports how late it woke, the margin is
1.5x the recent worst oversleep plus 10 µs (a peak tracker decaying by 1 % a tick),
clamped to ``[min_spin, spin]``. At real-time priority a sleeper wakes ~15 µs late, so
the margin drops from 300 µs to a few tens and the CPU spent spinning with it.

The last ``final_spin`` seconds spin on the clock alone, except while the caller's
``awaiting()`` says a frame is still due by this deadline (the plant: the command that
answers the previous measurement): then the bus is polled (timeout 0) to the deadline,
so a command that arrives in those last microseconds is taken, not counted as a miss; the
tick is then late by at most one poll, and only in a cycle whose command was late.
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
    adaptive : bool
        Let the spin margin follow the observed oversleep (``spin`` is then its ceiling).
    min_spin : float
        Floor of the adaptive margin (s).
    final_spin : float
        The last stretch before the deadline spins on the clock alone, without polling
        (s): one poll can cost more than what is left.

    Examples
    --------
    >>> pacer = Pacer(0.001)
    >>> pacer.start()
    >>> late = pacer.wait(1, lambda timeout: None)
    >>> late >= 0.0
    True
    """

    def __init__(self, period: float, *, spin: float = 300e-6,
                 clock: Callable[[], float] = time.perf_counter,
                 adaptive: bool = False, min_spin: float = 20e-6,
                 final_spin: float = 20e-6) -> None:
        if not period > 0.0:
            raise ValueError(f"period must be > 0, got {period!r}")
        if not 0.0 <= min_spin <= spin:
            raise ValueError(f"need 0 <= min_spin <= spin, got {min_spin!r}, {spin!r}")
        self.period = period
        self.spin = spin
        self.max_spin = spin
        self.min_spin = min_spin
        self.adaptive = adaptive
        self.final_spin = final_spin
        self.clock = clock
        self.t0 = 0.0
        self._oversleep_peak = 0.0
        if adaptive:
            self.spin = min_spin

    def start(self, t0: float | None = None) -> None:
        """Fix tick 0 at ``t0`` (default: now)."""
        self.t0 = self.clock() if t0 is None else t0

    def deadline(self, k: int) -> float:
        """When tick ``k`` is due (clock s)."""
        return self.t0 + k * self.period

    def wait(self, k: int, poll: Callable[[float], None],
             awaiting: Callable[[], bool] | None = None) -> float:
        """Wait for tick ``k``, polling meanwhile; return its lateness (s, >= 0).

        ``poll(timeout)`` is called with the time left minus the spin margin while
        that is positive, with 0 while spinning, and in the last ``final_spin`` seconds
        only while ``awaiting()`` is true (without ``awaiting``: not at all).
        """
        due = self.t0 + k * self.period
        clock = self.clock
        if self.adaptive:
            self._oversleep_peak *= 0.99
        while True:
            now = clock()
            left = due - now
            if left <= 0.0:
                return now - due
            if left > self.spin:
                timeout = left - self.spin
                poll(timeout)
                if self.adaptive:
                    over = clock() - (now + timeout)
                    self._oversleep_peak = max(self._oversleep_peak, over)
                    self.spin = min(self.max_spin,
                                    max(self.min_spin, 1.5 * self._oversleep_peak + 10e-6))
            elif left > self.final_spin or (awaiting is not None and awaiting()):
                poll(0.0)
            else:
                # the last few µs: the clock alone (a poll may cost more than what is left)
                while clock() < due:
                    pass
