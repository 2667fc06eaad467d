"""Order statistics and histograms of timing samples (wall µs), cyclictest style."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Sequence


def summary_us(values: Sequence[float] | np.ndarray[Any, Any]) -> dict[str, float | None]:
    """``{min, p50, p99, max}`` of samples in µs; None for an empty sample."""
    data = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(data)
    if not finite.all():  # a copy only when there is something to drop
        data = data[finite]
    del finite
    if data.size == 0:
        return {"min": None, "p50": None, "p99": None, "max": None}
    p50, p99 = np.percentile(data, [50, 99])  # one sorted copy for both
    return {"min": float(data.min()), "p50": float(p50), "p99": float(p99),
            "max": float(data.max())}


def histogram_us(values: Sequence[float] | np.ndarray[Any, Any], *,
                 bins: int = 40) -> dict[str, list[float] | list[int]]:
    """Histogram with ``bins`` bins on a 1-2-5 µs grid covering the samples."""
    data = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(data)
    if not finite.all():
        data = data[finite]
    del finite
    if data.size == 0:
        return {"edges_us": [], "counts": []}
    span = max(float(data.max()), 1.0)
    raw = span / bins
    magnitude = 10.0 ** np.floor(np.log10(raw))
    width = next(m * magnitude for m in (1.0, 2.0, 5.0, 10.0) if m * magnitude >= raw)
    edges = np.arange(0.0, width * (bins + 1) + 0.5 * width, width)[: bins + 1]
    counts, _ = np.histogram(np.clip(data, 0.0, edges[-1]), bins=edges)
    return {"edges_us": edges.tolist(), "counts": counts.astype(int).tolist()}
