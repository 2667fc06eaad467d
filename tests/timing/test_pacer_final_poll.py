"""The pacer's last stretch: while a frame is still awaited it polls the bus to the deadline
(a command arriving 10 µs before the tick is taken), otherwise it spins on the clock alone
(no poll at all in the last ``final_spin``)."""

from __future__ import annotations

import pytest

from hil.timing.pacer import Pacer

PERIOD = 700e-6
ARRIVES = PERIOD - 10e-6  # inside the final 20 µs of tick 1's wait


class _Bus:
    """A clock that advances 0.1 µs per read (0.5 µs per poll) and one frame due at
    ``ARRIVES``: a poll at or after that instant takes it."""

    def __init__(self) -> None:
        self.t = 0.0
        self.taken_at: float | None = None
        self.polls_in_final = 0

    def clock(self) -> float:
        self.t += 1e-7
        return self.t

    def poll(self, timeout: float) -> None:
        if PERIOD - self.t <= 20e-6:
            self.polls_in_final += 1
        self.t += timeout if timeout > 0.0 else 5e-7
        if self.taken_at is None and self.t >= ARRIVES:
            self.taken_at = self.t

    def awaiting(self) -> bool:
        return self.taken_at is None


@pytest.mark.parametrize("awaited", [True, False])
def test_final_stretch_polls_only_while_a_frame_is_awaited(awaited: bool) -> None:
    bus = _Bus()
    pacer = Pacer(PERIOD, clock=bus.clock)
    pacer.start(0.0)
    late = pacer.wait(1, bus.poll, bus.awaiting if awaited else None)
    if awaited:
        assert bus.taken_at is not None
        assert bus.taken_at <= PERIOD  # taken before the deadline: no miss
        assert late < 1e-6  # one poll's overrun at most
    else:
        assert bus.taken_at is None  # the clock alone: the frame waits for the next poll
        assert bus.polls_in_final == 0
        assert late < 1e-6
