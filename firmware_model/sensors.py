"""Decoding of the raw sensor codes: ADC phase currents and the wrapping encoder.

* Phase currents: ``i = code * adc_lsb`` (A); ``i_c = -i_a - i_b``; amplitude-
  invariant Clarke then gives ``i_alpha = i_a``, ``i_beta = (i_a + 2 i_b)/sqrt(3)``.
* Encoder: ``encoder_counts`` per mechanical turn, zero on the d axis, wraps every
  revolution; the firmware decodes the *centre* of a count, ``(count + 1/2) 2 pi / N``
  (the encoder floors, so the lower edge is biased by half a count).
  :class:`EncoderUnwrapper` accumulates the shortest signed count difference into a
  multi-turn count (valid while the rotor turns less than half a revolution per sample).
  The first reading is taken in ``[-N/2, N/2)`` so a rotor starting just below zero
  does not start one turn away.

Examples
--------
>>> enc = EncoderUnwrapper(65536)
>>> enc.update(65535), enc.update(1)
(-1, 1)
"""

from __future__ import annotations

import math

from firmware_model.jit import kernel

_SQRT3 = math.sqrt(3.0)


def currents_alpha_beta(i_a_code: int, i_b_code: int, adc_lsb: float) -> tuple[float, float]:
    """alpha-beta current (A) from the two phase ADC codes (LSB ``adc_lsb`` A)."""
    i_a = i_a_code * adc_lsb
    i_b = i_b_code * adc_lsb
    return i_a, (i_a + 2.0 * i_b) / _SQRT3


class EncoderUnwrapper:
    """Multi-turn count from a wrapping encoder count.

    Parameters
    ----------
    counts_per_rev : int
        Counts per mechanical revolution (a power of two is not required).
    """

    __slots__ = ("_last", "_n", "_total")

    def __init__(self, counts_per_rev: int) -> None:
        if counts_per_rev < 2:
            raise ValueError(f"counts_per_rev must be >= 2, got {counts_per_rev!r}")
        self._n = counts_per_rev
        self._last = -1
        self._total = 0

    @property
    def radians_per_count(self) -> float:
        """Mechanical angle of one count, rad."""
        return 2.0 * math.pi / self._n

    def reset(self) -> None:
        """Forget the history: the next reading starts a new count."""
        self._last = -1
        self._total = 0

    def update(self, count: int) -> int:
        """Multi-turn count after reading ``count`` (0..N-1)."""
        total = unwrap_count(self._last, self._total, int(count), self._n)
        self._last = count
        self._total = total
        return total


@kernel
def unwrap_count(last: int, total: int, count: int, n: int) -> int:
    """Kernel of :meth:`EncoderUnwrapper.update`: new multi-turn count (ints only).

    ``last < 0`` means no previous reading: ``count`` is then taken in ``[-n/2, n/2)``.
    """
    half = n // 2
    if last < 0:
        return count - n if count >= half else count
    delta = (count - last) % n
    if delta >= half:
        delta -= n
    return total + delta
