"""Paced receiving (real time): a live stream's own bursts are taken, a fast forger is bounded.

A real-time receiver's clock is the frames' bus time stamps in periods. A sender behind its
schedule (descheduled on a loaded host, in its first ticks or later) catches up with a burst
of in-sequence frames, which must all be taken: the CI host showed a plant 14 periods late
on its fourth frame, then 15 frames in one period. A second sender that writes the next
counter ten times per period must get no further ahead of the live sender's schedule than
``PACE_START_PERIODS`` plus the lateness the live stream itself built up.
"""

from __future__ import annotations

import pytest

from hil.link.sequence import (
    PACE_DRIFT_KEEP,
    PACE_FLOOR_PERIODS,
    PACE_START_PERIODS,
    SeqStatus,
    SequenceChecker,
)


def _paced() -> SequenceChecker:
    return SequenceChecker(256, paced=True, silence=10.0, first=0)


@pytest.mark.parametrize("stall_at", [1, 3, 100])
@pytest.mark.parametrize("stall", [2.0, 20.0, 63.0, 500.0])
def test_a_burst_after_a_stall_of_the_sender_is_taken_whole(stall_at: int, stall: float) -> None:
    seq = _paced()
    # frame k is due at k; frames from stall_at on were held up `stall` periods, then sent
    # back to back (40 per period) until the sender is on its schedule again
    t_free = stall_at + stall
    now = 0.0
    statuses = []
    for k in range(stall_at + int(stall) + 50):
        due = float(k)
        now = due if k < stall_at else max(due, now + 0.025, t_free)
        statuses.append(seq.check(k, now))
    assert statuses[0] is SeqStatus.FIRST
    assert all(s is SeqStatus.OK for s in statuses[1:])
    assert seq.stats.lost == 0
    assert seq.stats.out_of_order == 0


def test_a_late_first_frame_and_a_burst_after_it_are_taken() -> None:
    """The first frame itself late: the sender's schedule began before it was seen."""
    seq = _paced()
    # periods; the burst then runs ahead of frame 0's pace by up to 30 (the start allowance
    # of 64 periods, fading by 0.5 per frame meanwhile, covers up to ~42)
    late_first = 30.0
    now = late_first
    for k in range(200):
        now = max(float(k), now + 0.02) if k else late_first
        assert seq.check(k, now).accepted, k
    assert seq.stats.lost == 0


def test_a_late_first_frame_after_the_senders_start_is_measured_from_it() -> None:
    """The plant's RUNNING heartbeat marks its schedule's start: the first frame's
    lateness is known, the burst after it taken, and nothing more is granted."""
    seq = _paced()
    seq.pace_from(0.0)
    now = 90.0  # descheduled for 90 periods before its first frame (beyond 64)
    for k in range(300):
        now = max(float(k), now + 0.02) if k else now
        assert seq.check(k, now).accepted, k
    assert seq.stats.lost == 0
    assert seq.stats.out_of_order == 0


def _forged_lead(forger_from_period: float, *, announced: bool = False) -> int:
    """Largest lead of the reference over the live sender's counter: the live sender on its
    pace (counter k at period k), a forger sending the next counter every 0.1 period from
    ``forger_from_period`` on, for 2000 periods."""
    seq = _paced()
    if announced:
        seq.pace_from(0.0)
    lead = 0
    legit = 0
    for tick in range(20_000):
        now = tick / 10.0
        if tick % 10 == 0:
            legit = tick // 10
            seq.check(legit % 256, now)
        elif now >= forger_from_period and seq.last is not None:
            seq.check(seq.last + 1, now)  # what a forger who knows the CRC would send
        if seq.last is not None:
            lead = max(lead, (seq.last - legit + 128) % 256 - 128)
    return lead


def test_a_forger_ten_times_faster_gets_no_further_ahead_than_the_bound() -> None:
    # the bound: the allowance left, half a period of jitter, the next counter due within a
    # period, and the pace following a faster clock by 0.5/1024 period per taken frame
    drift = 2000 * 0.5 * (1.0 - PACE_DRIFT_KEEP)
    # from the start: the live stream kept its pace, the start allowance is all it gets
    assert _forged_lead(0.0) <= PACE_START_PERIODS + 1.5 + drift
    # the sender announced its start: no start allowance to take
    assert _forged_lead(0.0, announced=True) <= PACE_FLOOR_PERIODS + 1.5 + drift
    # once the start allowance has faded: a period or two, not 64 (nor 10 per period)
    assert _forged_lead(500.0) <= PACE_FLOOR_PERIODS + 1.5 + drift
    # not a test of nothing: without pacing the forger runs the counter away at once
    free = SequenceChecker(256, silence=10.0, first=0)
    free.check(0, 0.0)
    for tick in range(1, 10):
        free.check((free.last or 0) + 1, tick / 10.0)
    assert free.last == 9


def test_a_forward_jump_needs_the_time_of_the_frames_it_skips() -> None:
    seq = _paced()
    assert seq.check(0, 0.0) is SeqStatus.FIRST
    assert seq.check(1, 1.0) is SeqStatus.OK
    # counter 4 (two frames lost) 1.2 periods after counter 1: too soon for 2 lost frames
    assert seq.check(4, 2.2) is SeqStatus.OUT_OF_ORDER
    assert seq.last == 1
    # the lost frames' time has passed: the jump is taken and bridged
    assert seq.check(4, 3.6) is SeqStatus.LOST
    assert seq.stats.lost == 2
