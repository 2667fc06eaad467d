"""Counter checking per received stream (AUTOSAR E2E style, counters wrap).

:class:`SequenceChecker` classifies each counter of one stream against the last accepted
one: the next value is ``OK``; a forward jump of 2..max_delta is ``LOST`` (the gap is
counted and the frame accepted); the same value again is ``DUPLICATE``; anything else is
``OUT_OF_ORDER`` (an old frame). Duplicates and out-of-order frames should be ignored.
Corrupt frames (bad CRC, DLC) of the stream are counted with :meth:`count_corrupt`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class SeqStatus(enum.Enum):
    """Classification of one received counter."""

    FIRST = "first"
    OK = "ok"
    LOST = "lost"
    DUPLICATE = "duplicate"
    OUT_OF_ORDER = "out_of_order"

    @property
    def accepted(self) -> bool:
        """True when the frame should be used (FIRST, OK, LOST)."""
        return self in (SeqStatus.FIRST, SeqStatus.OK, SeqStatus.LOST)


@dataclass(frozen=True, slots=True, kw_only=True)
class SequenceStats:
    """Counters of one stream: frames accepted, frames missing, and rejected frames."""

    accepted: int = 0
    lost: int = 0
    duplicate: int = 0
    out_of_order: int = 0
    corrupt: int = 0


class SequenceChecker:
    """Classify the counters of one stream.

    Parameters
    ----------
    modulus : int
        Counter range: 256 for profile 5 (8 bits), 16 for profile 2 (4 bits).
    max_delta : int, optional
        Largest forward jump still taken as loss; default ``modulus // 2``. Larger jumps
        (mod ``modulus``) count as out of order.

    Example
    -------
    >>> s = SequenceChecker(256)
    >>> [s.check(c).value for c in (10, 11, 11, 14, 12)]
    ['first', 'ok', 'duplicate', 'lost', 'out_of_order']
    >>> s.stats
    SequenceStats(accepted=3, lost=2, duplicate=1, out_of_order=1, corrupt=0)
    """

    def __init__(self, modulus: int = 256, *, max_delta: int | None = None) -> None:
        if modulus < 2:
            raise ValueError(f"modulus must be >= 2, got {modulus!r}")
        self.modulus = modulus
        self.max_delta = modulus // 2 if max_delta is None else max_delta
        if not 1 <= self.max_delta < modulus:
            raise ValueError(f"max_delta must be 1..{modulus - 1}, got {self.max_delta!r}")
        self.reset()

    def reset(self) -> None:
        """Forget the last counter and zero the statistics."""
        self.last: int | None = None
        self.last_gap = 0
        self._accepted = 0
        self._lost = 0
        self._duplicate = 0
        self._out_of_order = 0
        self._corrupt = 0

    def resync(self) -> None:
        """Forget the last counter only (the next one is FIRST), e.g. after a reset."""
        self.last = None

    def check(self, counter: int) -> SeqStatus:
        """Classify ``counter`` and update the statistics; accepted ones become ``last``."""
        last = self.last
        if last is None:
            self.last = counter % self.modulus
            self._accepted += 1
            self.last_gap = 0
            return SeqStatus.FIRST
        delta = (counter - last) % self.modulus
        if delta == 1:
            self.last = counter % self.modulus
            self._accepted += 1
            self.last_gap = 0
            return SeqStatus.OK
        if delta == 0:
            self._duplicate += 1
            return SeqStatus.DUPLICATE
        if delta <= self.max_delta:
            self.last = counter % self.modulus
            self._accepted += 1
            self.last_gap = delta - 1
            self._lost += delta - 1
            return SeqStatus.LOST
        self._out_of_order += 1
        return SeqStatus.OUT_OF_ORDER

    def count_corrupt(self) -> None:
        """Count one corrupt frame of this stream (it carries no usable counter)."""
        self._corrupt += 1

    @property
    def stats(self) -> SequenceStats:
        """A snapshot of the counters."""
        return SequenceStats(
            accepted=self._accepted,
            lost=self._lost,
            duplicate=self._duplicate,
            out_of_order=self._out_of_order,
            corrupt=self._corrupt,
        )
