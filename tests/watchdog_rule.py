"""The real-time watchdog's rule, restated from its specification for the tests that check
when the plant tripped (:mod:`hil.runtime.plant_node`).

The ticks after the first unanswered measurement went out count for the time they gave the
firmware: a whole tick from half a period after the previous one on, else the fraction of a
period that passed. The watchdog trips at the first tick at which they add up to
``watchdog`` (on a plant that keeps time: exactly ``watchdog`` ticks after the last answer).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import NDArray


def expected_trip(ticks: Sequence[float] | NDArray[np.float64], last_answered: int,
                  watchdog: int, *, period: float) -> int:
    """The tick the watchdog is specified to trip at, from the plant's tick times (s);
    -1 when it should not have tripped."""
    credit = 0.0
    for k in range(last_answered + 2, len(ticks)):
        dt = float(ticks[k] - ticks[k - 1])
        credit += 1.0 if dt >= 0.5 * period else max(dt, 0.0) / period
        if credit >= watchdog - 0.5:
            return k
    return -1


def plant_ticks(nodes: Path) -> NDArray[np.float64]:
    """The plant's tick times (s) from a run's ``nodes`` folder (``plant_tick.f64``)."""
    return np.fromfile(Path(nodes) / "plant_tick.f64", dtype=np.float64)
