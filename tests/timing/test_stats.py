"""Streamed timing statistics equal numpy's on the whole column, bit for bit."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest

from hil.store.records import ArrayTable, column, column_blocks
from hil.timing import stats

if TYPE_CHECKING:
    from numpy.typing import NDArray

RNG = np.random.default_rng(12)
QS = [0, 1, 50, 99, 99.9, 100]

SAMPLES = {
    "normal": RNG.normal(size=5001),
    # heavy tail: a narrow bulk and outliers 1e4 x away (a latency column with stalls)
    "stalls": np.r_[RNG.normal(500.0, 20.0, 150_000), RNG.uniform(5e3, 5e6, 300)],
    # more ties than one bin may hold (COLLECT_MAX): lockstep's all-zero lateness
    "ties": np.r_[np.zeros(100_000), 1.0, 2.0],
    "few levels": RNG.integers(0, 5, size=120_000).astype(float),
    "one": np.array([3.0]),
    "non-finite": np.r_[RNG.normal(size=99), np.nan, np.inf, -np.inf],
    "subnormal": np.array([1e-300, 5e-324, 0.0] * 30_000),
}


def _blocks(x: NDArray[np.float64], size: int) -> stats.Blocks:
    return lambda: (x[i:i + size] for i in range(0, x.size, size))


@pytest.mark.parametrize("name", list(SAMPLES))
@pytest.mark.parametrize("size", [1000, 8192])
def test_percentiles_equal_numpy_on_the_whole_column(name: str, size: int) -> None:
    x = SAMPLES[name]
    want = np.percentile(x[np.isfinite(x)], QS)
    got = stats.percentiles(_blocks(x, size), QS)
    assert np.array_equal(want, got), (want, got)  # exact: same order statistics, same lerp


def test_order_statistics_are_exact_on_a_column_wider_than_a_bin() -> None:
    x = RNG.exponential(size=300_000)
    ranks = [0, 1, 149_999, 150_000, 299_999]
    assert stats.order_statistics(_blocks(x, 4096), ranks) == np.sort(x)[ranks].tolist()
    with pytest.raises(ValueError, match="outside a sample of 300000"):
        stats.order_statistics(_blocks(x, 4096), [300_000])


def test_summary_and_histogram_of_blocks_equal_those_of_the_array() -> None:
    x = SAMPLES["stalls"]
    whole = stats.summary_us(x)
    assert stats.summary_blocks(_blocks(x, 777)) == whole
    assert whole["min"] == x.min()
    assert whole["max"] == x.max()
    hist = stats.histogram_blocks(_blocks(x, 777))
    counts, _ = np.histogram(np.clip(x, 0.0, hist["edges_us"][-1]), bins=hist["edges_us"])
    assert hist["counts"] == counts.tolist()
    assert sum(hist["counts"]) == x.size
    assert stats.summary_us([]) == {"min": None, "p50": None, "p99": None, "max": None}
    assert stats.histogram_us([]) == {"edges_us": [], "counts": []}


def test_differences_and_maps_across_block_boundaries() -> None:
    t = np.cumsum(RNG.uniform(0.9e-3, 1.1e-3, 10_001))
    got = np.concatenate(list(stats.differences(_blocks(t, 1000))()))
    assert np.array_equal(got, np.diff(t))
    scaled = stats.mapped(_blocks(t, 1000), lambda v: v[v > 5.0] * 1e6)
    assert np.array_equal(np.concatenate(list(scaled())), t[t > 5.0] * 1e6)


def test_a_table_column_as_blocks_is_the_column() -> None:
    table = ArrayTable(RNG.normal(size=(20_000, 3)))
    source = column_blocks(table, 2, stop=15_000, block=4096)
    parts = list(source())
    assert [p.size for p in parts] == [4096, 4096, 4096, 2712]
    assert np.array_equal(np.concatenate(parts), table.data[:15_000, 2])
    assert np.array_equal(np.concatenate(list(source())), column(table, 2, 15_000))
