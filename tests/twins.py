"""A run against its offline twin, bit for bit: the bench's central claim, in one place."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from hil.report.outputs import trace_arrays
from hil.runtime.offline import simulate

if TYPE_CHECKING:
    from collections.abc import Mapping

    from numpy.typing import NDArray

    from hil.config import BenchConfig


def assert_columns_equal(got: Mapping[str, Any], want: Mapping[str, NDArray[Any]]) -> None:
    """Every column of ``want`` is in ``got`` (a dict or an open ``.npz``) with the same
    values bit for bit, NaN equal to NaN; the failing column's name is the message."""
    for key, column in want.items():
        assert np.array_equal(got[key], column, equal_nan=True), key


def offline_trace(config: BenchConfig) -> dict[str, NDArray[Any]]:
    """The ``trace.npz`` columns of ``config``'s offline run (the twin of a bench run)."""
    result = simulate(config)
    return trace_arrays(config, result.plant, result.firmware)
