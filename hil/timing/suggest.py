"""The smallest real-time scale a link can hold, estimated from its echo round trip.

A real-time bench with actuation delay 1 needs each command back before the *next*
tick, so a tick misses its deadline when the round trip exceeds the wall period
``T_s * time_scale``. Given the round trips a ``hil probe`` measured (an echo node on
the same bus: the floor the bench's own latency sits on), the thresholds of a config
translate into a wall period:

================================  ==========================================================
threshold                         wall period it needs
================================  ==========================================================
``max_deadline_miss_ratio`` m     the (1 - m) quantile of the round trip x ``overhead``
``max_latency_p99_period_ratio``  p99 round trip x ``overhead`` / ratio
r
``max_latency_p99_us``            no period can help when p99 x ``overhead`` exceeds it
================================  ==========================================================

``overhead`` is what the bench adds to a bare echo (the plant's step and heartbeat,
the firmware's EKF + MPC step, one more client on a hub); 1.5 by default, the factor
``benchmarks/bench_realtime.py`` measures as bench latency p50 / echo p50. The
suggestion is the smallest scale meeting all of them, times ``margin`` (1.5: what the
shipped real-time config keeps), rounded up to a multiple of 4. It is an estimate; the
benchmark runs the bench itself to confirm.

Examples
--------
>>> s = suggest_time_scale([300.0] * 990 + [900.0] * 10, control_period=25e-6,
...                        max_deadline_miss_ratio=0.001, max_latency_p99_period_ratio=0.5)
>>> s.limiting, s.min_period_us, s.time_scale
('deadline misses', 1350.0, 84.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True, kw_only=True)
class TimeScaleSuggestion:
    """A proposed ``[timing] time_scale`` and why.

    ====================  =======  ==================================================
    field                 unit     meaning
    ====================  =======  ==================================================
    ``time_scale``        -        suggested scale (margin included, rounded up)
    ``min_period_us``     wall µs  smallest wall period meeting every threshold
    ``limiting``          -        which threshold sets ``min_period_us``
    ``needs_us``          wall µs  the period each threshold needs, by name
    ``feasible``          -        False when no period meets ``max_latency_p99_us``
    ====================  =======  ==================================================
    """

    time_scale: float
    min_period_us: float
    limiting: str
    needs_us: dict[str, float]
    feasible: bool = True


def suggest_time_scale(
    rtt_us: list[float] | np.ndarray,
    *,
    control_period: float,
    max_deadline_miss_ratio: float = 0.001,
    max_latency_p99_period_ratio: float | None = None,
    max_latency_p99_us: float | None = None,
    overhead: float = 1.5,
    margin: float = 1.5,
) -> TimeScaleSuggestion:
    """Smallest time scale the measured round trips allow (see the module docstring).

    Parameters
    ----------
    rtt_us : sequence of float
        Echo round trips (wall µs), at least 100.
    control_period : float
        Simulated control period T_s (s).
    overhead, margin : float
        Bench latency / echo latency; safety factor on the result.

    Raises
    ------
    ValueError
        Too few samples or a non-positive factor.
    """
    rtt = np.asarray(rtt_us, dtype=np.float64)
    if rtt.size < 100:
        raise ValueError(f"need at least 100 round trips, got {rtt.size}")
    if not (overhead > 0.0 and margin > 0.0 and control_period > 0.0):
        raise ValueError("overhead, margin and control_period must be > 0")
    quantile = 1.0 - max_deadline_miss_ratio
    needs = {"deadline misses": float(np.quantile(rtt, quantile)) * overhead}
    p99 = float(np.percentile(rtt, 99)) * overhead
    if max_latency_p99_period_ratio is not None:
        needs["latency p99"] = p99 / max_latency_p99_period_ratio
    feasible = max_latency_p99_us is None or p99 <= max_latency_p99_us
    limiting = max(needs, key=lambda k: needs[k])
    period_us = needs[limiting]
    scale = period_us * 1e-6 / control_period * margin
    return TimeScaleSuggestion(time_scale=float(4 * math.ceil(scale / 4)),
                               min_period_us=period_us, limiting=limiting, needs_us=needs,
                               feasible=feasible)
