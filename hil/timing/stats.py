"""Order statistics and histograms of timing samples (wall µs), cyclictest style.

Every statistic is computed from a :data:`Blocks` source, a column read block by block
(each call of the source iterates the column anew), so a run's timing report holds a few
blocks and a histogram, never a column of the run's length: memory stays flat however
long the run. Percentiles are exact (numpy's ``linear`` method, the default of
:func:`numpy.percentile`): the order statistics they interpolate between are found by
narrowing a histogram over re-reads of the column (:func:`order_statistics`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Callable, Iterable, Iterator, Sequence

    from numpy.typing import NDArray

    Blocks = Callable[[], Iterable[NDArray[np.float64]]]
    """A re-readable column of samples: each call yields its values anew, block by block."""

NARROW_BINS = 4096
"""Bins of each narrowing pass of :func:`order_statistics`."""
COLLECT_MAX = 65536
"""A bin holding at most this many samples is read out and sorted (else narrowed)."""


def in_memory(values: Sequence[float] | NDArray[Any]) -> Blocks:
    """A :data:`Blocks` source of samples held in memory."""
    data = np.asarray(values, dtype=np.float64).ravel()
    return lambda: (data,)


def finite_blocks(blocks: Blocks) -> Iterator[NDArray[np.float64]]:
    """The finite values of each block (NaN / inf dropped), as float64."""
    for block in blocks():
        data = np.asarray(block, dtype=np.float64).ravel()
        finite = np.isfinite(data)
        yield data if finite.all() else data[finite]


def extent(blocks: Blocks) -> tuple[int, float, float]:
    """Count, min and max of the column's finite samples (0, inf, -inf: none)."""
    n, lo, hi = 0, math.inf, -math.inf
    for data in finite_blocks(blocks):
        if data.size:
            n += int(data.size)
            lo = min(lo, float(data.min()))
            hi = max(hi, float(data.max()))
    return n, lo, hi


def order_statistics(blocks: Blocks, ranks: Sequence[int], *,
                     known: tuple[int, float, float] | None = None) -> list[float]:
    """The ``ranks``-th smallest finite values (0-based) of the column, exactly.

    Each rank is narrowed to a value interval holding few samples: the interval's extent
    (its samples' min and max; equal: found), then a histogram of :data:`NARROW_BINS`
    bins over it picks the bin the rank falls in, until the interval holds at most
    :data:`COLLECT_MAX` samples, which are read out and sorted. A pass reads the column
    once for all ranks; memory is the bins plus those samples.
    """
    n, lo, hi = known if known is not None else extent(blocks)
    for rank in ranks:
        if not 0 <= rank < n:
            raise ValueError(f"rank {rank} outside a sample of {n}")
    # per rank: samples in [a, b] (both inclusive), `below` samples known smaller than a
    todo: dict[int, _Interval] = {rank: _Interval(lo, hi, n, 0) for rank in set(ranks)}
    found: dict[int, float] = {}
    while todo:
        for rank, iv in list(todo.items()):
            if iv.lo == iv.hi and iv.count:
                found[rank] = iv.lo
                del todo[rank]
        collect = {rank: iv for rank, iv in todo.items() if iv.count <= COLLECT_MAX}
        narrow = {rank: iv for rank, iv in todo.items() if iv.count > COLLECT_MAX}
        if collect:
            parts: dict[int, list[NDArray[np.float64]]] = {rank: [] for rank in collect}
            for data in finite_blocks(blocks):
                for rank, iv in collect.items():
                    parts[rank].append(data[(data >= iv.lo) & (data <= iv.hi)])
            for rank, iv in collect.items():
                values = np.sort(np.concatenate(parts[rank]))
                found[rank] = float(values[rank - iv.below])
                del todo[rank]
        if not narrow:
            continue
        edges = {rank: np.linspace(iv.lo, iv.hi, NARROW_BINS + 1) for rank, iv in narrow.items()}
        counts = {rank: np.zeros(NARROW_BINS, dtype=np.int64) for rank in narrow}
        for data in finite_blocks(blocks):
            for rank, iv in narrow.items():
                inside = data[(data >= iv.lo) & (data <= iv.hi)]
                # bin j holds edges[j] <= x < edges[j+1]; the last one also x == hi
                index = np.minimum(np.searchsorted(edges[rank], inside, side="right") - 1,
                                   NARROW_BINS - 1)
                counts[rank] += np.bincount(index, minlength=NARROW_BINS)
        for rank, iv in narrow.items():
            cumulative = np.cumsum(counts[rank]) + iv.below
            j = int(np.searchsorted(cumulative, rank, side="right"))
            below = int(cumulative[j - 1]) if j else iv.below
            a, b = float(edges[rank][j]), float(edges[rank][j + 1])
            upper = b if j == NARROW_BINS - 1 else float(np.nextafter(b, -math.inf))
            count = int(counts[rank][j])
            todo[rank] = (_Interval(a, upper, count, below) if count <= COLLECT_MAX
                          else _shrunk(blocks, a, upper, below))
    return [found[rank] for rank in ranks]


@dataclass(frozen=True, slots=True)
class _Interval:
    lo: float
    hi: float
    count: int
    below: int


def _shrunk(blocks: Blocks, a: float, b: float, below: int) -> _Interval:
    """The interval ``[a, b]`` shrunk to the extent of the samples in it."""
    count, lo, hi = 0, math.inf, -math.inf
    for data in finite_blocks(blocks):
        inside = data[(data >= a) & (data <= b)]
        if inside.size:
            count += int(inside.size)
            lo = min(lo, float(inside.min()))
            hi = max(hi, float(inside.max()))
    return _Interval(lo, hi, count, below)


def _lerp(a: float, b: float, t: float) -> float:
    """numpy's interpolation between neighbouring order statistics (``_lerp``)."""
    diff = b - a
    return b - diff * (1.0 - t) if t >= 0.5 else a + diff * t


def percentiles(blocks: Blocks, qs: Sequence[float], *,
                known: tuple[int, float, float] | None = None) -> list[float]:
    """Percentiles ``qs`` (0-100) of the finite values, as :func:`numpy.percentile`
    computes them (``linear``), without holding the column."""
    n, lo, hi = known if known is not None else extent(blocks)
    if n == 0:
        raise ValueError("percentiles of an empty sample")
    positions = []
    for q in qs:
        fraction = float(np.true_divide(q, 100))
        virtual = min(max((n - 1) * fraction, 0.0), n - 1.0)  # numpy's "linear" index
        below = math.floor(virtual)
        positions.append((below, min(below + 1, n - 1), virtual - below))
    ranks = sorted({r for below, above, _t in positions for r in (below, above)})
    values = dict(zip(ranks, order_statistics(blocks, ranks, known=(n, lo, hi)),
                      strict=True))
    return [_lerp(values[below], values[above], t) for below, above, t in positions]


def summary_blocks(blocks: Blocks, *, known: tuple[int, float, float] | None = None
                   ) -> dict[str, float | None]:
    """``{min, p50, p99, max}`` of a column's finite samples; None for an empty one
    (``known``: the column's :func:`extent`, when already read)."""
    n, lo, hi = known if known is not None else extent(blocks)
    if n == 0:
        return {"min": None, "p50": None, "p99": None, "max": None}
    p50, p99 = percentiles(blocks, [50, 99], known=(n, lo, hi))
    return {"min": lo, "p50": p50, "p99": p99, "max": hi}


def summary_us(values: Sequence[float] | NDArray[Any]) -> dict[str, float | None]:
    """``{min, p50, p99, max}`` of samples in µs; None for an empty sample."""
    return summary_blocks(in_memory(values))


def histogram_blocks(blocks: Blocks, *, bins: int = 40,
                     known: tuple[int, float, float] | None = None,
                     ) -> dict[str, list[float] | list[int]]:
    """Histogram with ``bins`` bins on a 1-2-5 µs grid covering the column's samples
    (``known``: the column's :func:`extent`, when already read)."""
    n, _lo, hi = known if known is not None else extent(blocks)
    if n == 0:
        return {"edges_us": [], "counts": []}
    span = max(hi, 1.0)
    raw = span / bins
    magnitude = 10.0 ** np.floor(np.log10(raw))
    width = next(m * magnitude for m in (1.0, 2.0, 5.0, 10.0) if m * magnitude >= raw)
    edges = np.arange(0.0, width * (bins + 1) + 0.5 * width, width)[: bins + 1]
    counts = np.zeros(edges.size - 1, dtype=np.int64)
    for data in finite_blocks(blocks):
        counts += np.histogram(np.clip(data, 0.0, edges[-1]), bins=edges)[0]
    return {"edges_us": edges.tolist(), "counts": counts.astype(int).tolist()}


def histogram_us(values: Sequence[float] | NDArray[Any], *,
                 bins: int = 40) -> dict[str, list[float] | list[int]]:
    """Histogram with ``bins`` bins on a 1-2-5 µs grid covering the samples."""
    return histogram_blocks(in_memory(values), bins=bins)


def mapped(blocks: Blocks, fn: Callable[[NDArray[np.float64]], NDArray[np.float64]]) -> Blocks:
    """The column with ``fn`` applied to each block (elementwise maps and filters)."""
    return lambda: (fn(np.asarray(block, dtype=np.float64)) for block in blocks())


def differences(blocks: Blocks) -> Blocks:
    """The column of successive differences (``numpy.diff`` across the blocks)."""
    def source() -> Iterator[NDArray[np.float64]]:
        previous: float | None = None
        for block in blocks():
            data = np.asarray(block, dtype=np.float64).ravel()
            if data.size == 0:
                continue
            if previous is None:
                yield np.diff(data)
            else:
                yield np.diff(data, prepend=previous)
            previous = float(data[-1])
    return source
