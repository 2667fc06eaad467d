"""SequenceChecker invariants under random loss, duplication and reordering."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.link.sequence import SeqStatus, SequenceChecker

pytestmark = pytest.mark.timeout(60)


@given(
    modulus=st.sampled_from([16, 256]),
    start=st.integers(0, 255),
    gaps=st.lists(st.integers(0, 6), min_size=1, max_size=300),
)
def test_losses_are_counted_exactly(modulus: int, start: int, gaps: list[int]) -> None:
    """Frames sent with counter += 1; ``gap`` frames dropped before each delivered one."""
    s = SequenceChecker(modulus, max_delta=7)
    counter = start % modulus
    s.check(counter)
    for gap in gaps:
        counter = (counter + gap + 1) % modulus
        status = s.check(counter)
        assert status is (SeqStatus.OK if gap == 0 else SeqStatus.LOST)
        assert s.last_gap == gap
    stats = s.stats
    assert stats.lost == sum(gaps)
    assert stats.accepted == len(gaps) + 1
    assert stats.duplicate == stats.out_of_order == 0


@given(st.lists(st.integers(0, 255), min_size=1, max_size=300))
def test_every_counter_is_classified_once(counters: list[int]) -> None:
    s = SequenceChecker(256)
    results = [s.check(c) for c in counters]
    stats = s.stats
    assert stats.accepted + stats.duplicate + stats.out_of_order + stats.sync == len(counters)
    assert results[0] is SeqStatus.FIRST
    assert stats.accepted == sum(r.accepted for r in results)


@given(st.integers(0, 255), st.integers(1, 127))
def test_a_late_frame_is_out_of_order_and_does_not_move_last(start: int, back: int) -> None:
    s = SequenceChecker(256)
    s.check(start)
    assert s.check((start - back) % 256) is SeqStatus.OUT_OF_ORDER
    assert s.last == start
    assert s.check((start + 1) % 256) is SeqStatus.OK
