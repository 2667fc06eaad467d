"""E2E receiving of one counted stream: the AUTOSAR profile check and state machine.

:class:`SequenceChecker` runs, per received stream (one CAN id), the counter check of the
AUTOSAR E2E profiles 2/5 (``E2E_P0xCheck``) and a receiver state machine in the spirit of
``E2E_SMCheck``. The CRC is checked by the codec before; a frame that fails it reaches
the checker only as :meth:`count_corrupt`.

Profile check, against the reference counter ``last`` (``delta = counter - last`` modulo
the counter range):

==============  =========================  ============================================
status          AUTOSAR                    when / what happens
==============  =========================  ============================================
FIRST           INITIAL                    first frame after reset: taken, sets ``last``
OK              OK                         ``delta == 1``: taken
LOST            OKSOMELOST                 ``2 <= delta <= max_delta``: taken, the
                                           ``delta - 1`` missing frames counted as lost
DUPLICATE       REPEATED                   ``delta == 0``: dropped
OUT_OF_ORDER    WRONGSEQUENCE              any other delta (an old, replayed or forged
                                           frame): dropped, ``last`` kept; the counter
                                           opens a *candidate* sequence
SYNC            (SM state SYNC)            in sequence with the candidate, not with
                                           ``last``: dropped, counted toward ``min_ok``
RESYNC          (SM SYNC -> VALID)         the ``min_ok``-th frame in a row of the
                                           candidate *and* the stream silent for
                                           ``silence`` periods (nothing taken since):
                                           taken, the candidate becomes ``last`` (a
                                           peer that restarted after an outage)
==============  =========================  ============================================

Resynchronisation only after silence (``[link] resync_silence_periods``): a candidate
sequence is adopted only when no frame has been taken for at least ``silence`` periods of
the receiver's own clock (the ``now`` of :meth:`SequenceChecker.check`). While the
reference stream is live, old, replayed, reordered or forged frames, however many arrive
in a row, are dropped and counted (``out_of_order`` / ``sync``); they never become the
reference, so they never move a time base built on it. A receiver without a clock
(``silence=None``, the monitoring tools) adopts after ``min_ok`` frames as before.

State machine (:class:`E2eState`): ``NODATA`` (nothing since reset) -> ``INIT`` (one frame
taken) -> ``VALID`` (in sequence). A rejected frame (corrupt, repeated, wrong sequence)
makes it ``INVALID``; the reference is kept, so the next in-sequence frame of the
reference stream is taken again at once and the state is ``VALID``: one replayed or
forged frame costs itself, never the stream. When frames keep arriving in sequence with a
candidate instead, the state is ``SYNC``; after ``min_ok`` consecutive such frames the
checker adopts the candidate (``RESYNC``) and is ``VALID`` again. A resync therefore costs
``min_ok`` frames (those of the new sequence before adoption). Bound: after the last
foreign frame, the legitimate stream is taken again by its ``min_ok + 2``-th frame at the
latest (worst case: a forged frame became the reference; the legitimate frames open a
candidate adopted at its ``min_ok + 1``-th frame, unless one of them repeats the forged
counter, which is never taken, and the next then fits the reference). The stateful test
``tests/link/test_e2e_stateful.py`` checks this bound.

``max_delta`` is also the largest counter gap a receiver's time base bridges
(:mod:`firmware_model` advances its time by ``last_gap + 1`` periods): ``last_gap + 1``
is never above ``max_delta``, also after a resync (which bridges
``min(max_delta, periods of silence)``; a longer outage leaves the receiver behind its
peer by the rest: it is never told how long the outage was by a frame anyone can send).

The per-frame cost is a handful of integer operations; nothing is allocated.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

DEFAULT_MAX_DELTA = 4
"""Default ``[link] e2e_max_delta_counter``: gaps of up to 3 lost frames bridged exactly."""
DEFAULT_MIN_OK = 2
"""Default ``[link] e2e_min_ok_to_valid``: frames in a row of a new sequence to adopt it."""
DEFAULT_RESYNC_SILENCE = 10
"""Default ``[link] resync_silence_periods``: periods a stream must have been silent
(nothing taken) before a new counter sequence may be adopted."""
MAX_DELTA_LIMIT = 7
"""Largest ``max_delta`` allowed: below half the 4-bit counter range of profile 2, so a
replayed old frame is always told from a forward jump."""


class SeqStatus(enum.Enum):
    """Profile-check status of one received counter."""

    FIRST = "first"
    OK = "ok"
    LOST = "lost"
    DUPLICATE = "duplicate"
    OUT_OF_ORDER = "out_of_order"
    SYNC = "sync"
    RESYNC = "resync"

    @property
    def accepted(self) -> bool:
        """True when the frame should be used (FIRST, OK, LOST, RESYNC)."""
        return self in _ACCEPTED


_ACCEPTED = frozenset({SeqStatus.FIRST, SeqStatus.OK, SeqStatus.LOST, SeqStatus.RESYNC})


class E2eState(enum.Enum):
    """Receiver state of one stream."""

    NODATA = "nodata"
    INIT = "init"
    VALID = "valid"
    INVALID = "invalid"
    SYNC = "sync"


@dataclass(frozen=True, slots=True, kw_only=True)
class SequenceStats:
    """Counters of one stream.

    Every frame offered to the checker lands in exactly one of ``accepted``,
    ``duplicate``, ``out_of_order``, ``sync`` or ``corrupt``; ``lost`` counts frames that
    never arrived (counter gaps of accepted frames); ``resyncs`` how often a new sequence
    was adopted (each also counted in ``accepted``).
    """

    accepted: int = 0
    lost: int = 0
    duplicate: int = 0
    out_of_order: int = 0
    corrupt: int = 0
    sync: int = 0
    resyncs: int = 0



PACE_START_PERIODS = 64.0
"""Paced streams: how many periods of lateness a stream's first frame may have had (its
sender descheduled in its first ticks on a loaded host, then catching up in a burst of
in-sequence frames). This start allowance fades by :data:`PACE_FADE_PERIODS` per taken
frame down to :data:`PACE_FLOOR_PERIODS`: after the first 126 frames a foreign sender can
take a paced stream at most one period ahead of the live sender's own schedule."""
PACE_FADE_PERIODS = 0.5
"""Per taken frame, how much of the start allowance fades."""
PACE_FLOOR_PERIODS = 1.0
"""The allowance that stays: one period of jitter beyond the pace."""
PACE_DRIFT_KEEP = 1.0 - 1.0 / 1024.0
"""Per taken frame sooner than the pace, the share of its earliness kept: the pace follows
a sender whose clock runs faster than the receiver's (crystals differ by ~1e-4) by up to
0.5 / 1024 period per frame, and a foreign sender gains no more than that."""


class SequenceChecker:
    """E2E counter check and receiver state machine for one stream.

    Parameters
    ----------
    modulus : int
        Counter range: 256 for profile 5 (8 bits), 16 for profile 2 (4 bits).
    max_delta : int, optional
        Largest forward jump taken as loss (``[link] e2e_max_delta_counter``), 1..7;
        default :data:`DEFAULT_MAX_DELTA`.
    min_ok : int, optional
        Consecutive in-sequence frames of a new sequence before it is adopted
        (``[link] e2e_min_ok_to_valid``), >= 1; default :data:`DEFAULT_MIN_OK`.
    silence : float, optional
        Periods (of the ``now`` given to :meth:`check`) without a taken frame before a
        new sequence may be adopted (``[link] resync_silence_periods``); None: no
        silence needed (tools that only watch a bus).
    paced : bool, optional
        The stream's frames come once per period of ``now`` (real time, the frames' bus
        time stamps). A forward jump of ``delta >= 2`` is taken only ``delta - 1.5``
        periods after the last taken frame at the earliest (the ``delta - 1`` lost frames
        had time to be sent; half a period of jitter allowed; at least half a period).
        The next counter (``delta == 1``) sooner than its pace (the earliest pace the
        stream has shown, half a period of jitter allowed) is taken while the stream's
        own lateness covers it: the periods its frames came later than that pace (a
        sender behind its schedule after a host stall catches up in a burst) plus an
        allowance for a late first frame (a node descheduled in its first ticks):
        measured from :meth:`pace_from` when the sender announced its start, else
        :data:`PACE_START_PERIODS` fading to :data:`PACE_FLOOR_PERIODS`. A foreign
        sender can so take the stream at most that far ahead of the live sender's own
        schedule, and never faster than one frame per period after it; an earlier frame
        is dropped as out of order (a forger at 1 kHz cannot run a stream of 10 Hz).
    first : int, optional
        The counter a stream starts with (a bench run's measurements: 0): after a reset
        only that one is taken as the first frame, so a replay already on the bus
        cannot become the stream.

    Raises
    ------
    ValueError
        A modulus below 16, ``max_delta`` outside 1..7, ``min_ok`` below 1 or a
        negative ``silence``.

    Examples
    --------
    >>> s = SequenceChecker(256)
    >>> [s.check(c).value for c in (10, 11, 11, 13, 200, 14)]
    ['first', 'ok', 'duplicate', 'lost', 'out_of_order', 'ok']
    >>> s.stats
    SequenceStats(accepted=4, lost=1, duplicate=1, out_of_order=1, corrupt=0, sync=0, resyncs=0)
    >>> [s.check(c).value for c in (100, 101, 102)]  # a peer restarted at 100
    ['out_of_order', 'sync', 'resync']
    >>> s.state.value, s.last
    ('valid', 102)

    With a silence rule, a replay while the stream is live is never adopted:

    >>> s = SequenceChecker(256, silence=10)
    >>> [s.check(c, now=c).value for c in (120, 121)]
    ['first', 'ok']
    >>> [s.check(c, now=121.5).value for c in (50, 51, 52, 53)]
    ['out_of_order', 'sync', 'sync', 'sync']
    >>> s.check(122, now=122).value, s.last_gap
    ('ok', 0)
    >>> [s.check(c, now=140 + c).value for c in (0, 1, 2)]  # back after 18 silent periods
    ['out_of_order', 'sync', 'resync']
    >>> s.last_gap + 1  # bridged: at most max_delta periods
    4
    """

    __slots__ = (
        "_accepted",
        "_allow",
        "_cand",
        "_cand_first",
        "_cand_ok",
        "_corrupt",
        "_duplicate",
        "_late",
        "_lost",
        "_out_of_order",
        "_pace_from",
        "_resyncs",
        "_sync",
        "_taken_at",
        "consecutive_invalid",
        "first",
        "last",
        "last_gap",
        "max_delta",
        "min_ok",
        "modulus",
        "paced",
        "silence",
        "state",
    )

    def __init__(self, modulus: int = 256, *, max_delta: int | None = None,
                 min_ok: int | None = None, silence: float | None = None,
                 paced: bool = False, first: int | None = None) -> None:
        if modulus < 16:
            raise ValueError(f"modulus must be >= 16, got {modulus!r}")
        self.modulus = modulus
        self.max_delta = DEFAULT_MAX_DELTA if max_delta is None else max_delta
        if not 1 <= self.max_delta <= MAX_DELTA_LIMIT:
            raise ValueError(f"max_delta must be 1..{MAX_DELTA_LIMIT}, got {self.max_delta!r}")
        self.min_ok = DEFAULT_MIN_OK if min_ok is None else min_ok
        if self.min_ok < 1:
            raise ValueError(f"min_ok must be >= 1, got {self.min_ok!r}")
        if silence is not None and not silence >= 0.0:
            raise ValueError(f"silence must be >= 0 periods, got {silence!r}")
        self.silence = silence
        self.paced = paced
        self.first = first
        self.reset()

    def reset(self) -> None:
        """Back to NODATA and zero the statistics."""
        self.resync()
        self._accepted = 0
        self._lost = 0
        self._duplicate = 0
        self._out_of_order = 0
        self._corrupt = 0
        self._sync = 0
        self._resyncs = 0

    def resync(self) -> None:
        """Forget the reference (the next frame is FIRST), e.g. after a bench reset."""
        self.last: int | None = None
        self.last_gap = 0
        self._taken_at = 0.0
        self._late = 0.0
        self._allow = 0.0
        self._pace_from: float | None = None
        self.state = E2eState.NODATA
        self.consecutive_invalid = 0
        self._cand = -1
        self._cand_first = -1
        self._cand_ok = 0

    def check(self, counter: int, now: float = 0.0) -> SeqStatus:
        """Classify ``counter`` (CRC already good), update state and statistics.

        ``now`` is the receiver's clock in periods (only differences matter); it decides
        whether the stream has been silent long enough to adopt a new sequence.
        """
        mod = self.modulus
        counter %= mod
        last = self.last
        if last is None:
            if self.first is not None and counter != self.first:
                self._out_of_order += 1
                return SeqStatus.OUT_OF_ORDER
            self.last = counter
            self.last_gap = 0
            self._taken_at = now
            if self._pace_from is None:
                # the first frame may itself have come late (its sender descheduled)
                self._late = self._allow = PACE_START_PERIODS
            else:  # its sender said when its schedule began: how late it came is known
                self._allow = PACE_FLOOR_PERIODS
                self._late = PACE_FLOOR_PERIODS + max(0.0, now - self._pace_from)
            self._accepted += 1
            self.consecutive_invalid = 0
            self.state = E2eState.INIT
            self._cand = -1
            self._cand_ok = 0
            return SeqStatus.FIRST
        delta = (counter - last) % mod
        gap = now - self._taken_at
        late = self._late + gap - delta  # the stream's lateness once this frame is taken
        # paced: a forward jump needs the time its lost frames took; the next counter sooner
        # than its pace is taken while the lateness the stream built up covers it (frames a
        # host stall held up, then delivered in a burst, always in sequence)
        if 1 <= delta <= self.max_delta and not (self.paced and (
                late < -0.5 if delta == 1 else gap < delta - 1.5)):
            if self.paced:
                if late < 0.0:  # sooner than the pace (jitter, or a sender's faster clock):
                    late *= PACE_DRIFT_KEEP  # the pace follows, slowly
                # what is left of the start allowance is what the stream did not need; it
                # fades while the stream runs
                allow = min(self._allow, max(0.0, late))
                fade = max(0.0, min(PACE_FADE_PERIODS, allow - PACE_FLOOR_PERIODS))
                self._allow = allow - fade
                self._late = late - fade
            self.last = counter
            self.last_gap = delta - 1
            self._taken_at = now
            self._accepted += 1
            self._lost += delta - 1
            self.consecutive_invalid = 0
            self.state = E2eState.VALID
            self._cand = -1
            self._cand_ok = 0
            return SeqStatus.OK if delta == 1 else SeqStatus.LOST
        self.consecutive_invalid += 1
        if delta == 0:
            self._duplicate += 1
            self.state = E2eState.INVALID
            return SeqStatus.DUPLICATE
        cand = self._cand
        if cand >= 0 and 1 <= (counter - cand) % mod <= self.max_delta:
            self._cand = counter
            self._cand_ok += 1
            silent = now - self._taken_at
            if self._cand_ok >= self.min_ok and (self.silence is None
                                                 or silent >= self.silence):
                # adopt the new sequence after an outage. How long it was is not known
                # from the counters (anyone can send any): bridge at most max_delta
                # periods (the silence measured on our own clock, when there is one)
                span = (counter - self._cand_first) % mod + 1
                bridged = span if self.silence is None else int(silent)
                self.last = counter
                self.last_gap = max(0, min(self.max_delta, bridged) - 1)
                self._taken_at = now
                self._lost += self.last_gap
                self._accepted += 1
                self._resyncs += 1
                self.consecutive_invalid = 0
                self.state = E2eState.VALID
                self._cand = -1
                self._cand_ok = 0
                return SeqStatus.RESYNC
            self._sync += 1
            self.state = E2eState.SYNC
            return SeqStatus.SYNC
        self._out_of_order += 1
        self._cand = counter
        self._cand_first = counter
        self._cand_ok = 0
        self.state = E2eState.INVALID
        return SeqStatus.OUT_OF_ORDER

    def pace_from(self, now: float) -> None:
        """Before the first frame: the stream's sender began its schedule at ``now`` (no
        earlier), e.g. the heartbeat a plant sends as it starts its real-time loop; the
        first frame's lateness is then measured from it and the start allowance is
        :data:`PACE_FLOOR_PERIODS` instead of :data:`PACE_START_PERIODS`. Ignored once the
        stream has begun; the latest call before the first frame counts."""
        if self.last is None:
            self._pace_from = now

    def silent_for(self, now: float) -> float:
        """Periods since the last taken frame (``now`` on the clock :meth:`check` gets)."""
        return now - self._taken_at

    def count_foreign(self) -> None:
        """Count one frame with a good CRC another sender put on this stream (its content
        does not fit, e.g. a command answering no measurement we sent): out of order,
        the state and the reference untouched."""
        self._out_of_order += 1

    def count_corrupt(self) -> None:
        """Count one corrupt frame of this stream (bad CRC, DLC or value; no usable counter)."""
        self._corrupt += 1
        self.consecutive_invalid += 1
        if self.last is not None:
            self.state = E2eState.INVALID

    @property
    def stats(self) -> SequenceStats:
        """A snapshot of the counters."""
        return SequenceStats(
            accepted=self._accepted,
            lost=self._lost,
            duplicate=self._duplicate,
            out_of_order=self._out_of_order,
            corrupt=self._corrupt,
            sync=self._sync,
            resyncs=self._resyncs,
        )
