"""A run against its offline twin, bit for bit (the bench's central claim), and what an
interrupted run must leave behind: each in one place."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.report.outputs import trace_arrays
from hil.runtime.offline import simulate

if TYPE_CHECKING:
    from collections.abc import Mapping
    from pathlib import Path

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


def assert_partial_outputs(out: Path, *, fewer_than: int) -> dict[str, Any]:
    """An interrupted run's ``out``: ``metrics.json`` counts some steps but fewer than
    ``fewer_than``, and ``trace.npz`` holds exactly those steps. Returns the metrics."""
    metrics: dict[str, Any] = json.loads((out / "metrics.json").read_text())
    assert 0 < metrics["steps"] < fewer_than
    with np.load(out / "trace.npz") as trace:
        assert trace["t"].size == metrics["steps"]
    return metrics
