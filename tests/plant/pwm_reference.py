"""Test oracle: one centre-aligned PWM period as a list of constant-vector segments.

Written over the plant's kernels (``pwm_edges``, ``pwm_times``, ``segment_vector``); the
plant integrates the same instants inside its step, this list form is for the tests.
"""

from __future__ import annotations

from hil.plant.inverter import pwm_edges, pwm_times, segment_vector


def pwm_segments(
    duty_a: float, duty_b: float, duty_c: float, period: float
) -> list[tuple[float, int]]:
    """Split one centre-aligned PWM period into constant-vector segments.

    Leg x is high for ``t`` in ``[(1 - d_x) T/2, (1 + d_x) T/2]`` of the period, so
    the period starts and ends in state 000 (where the currents are sampled).

    Returns
    -------
    list of (duration_s, vector)
        Consecutive segments covering exactly ``period``; zero-length segments
        are dropped.
    """
    edges = pwm_edges(float(duty_a), float(duty_b), float(duty_c), float(period))
    times = pwm_times(edges, float(period))
    segments: list[tuple[float, int]] = []
    for i in range(7):
        start, end = times[i], times[i + 1]
        if end - start <= 0.0:
            continue
        segments.append((end - start, segment_vector(edges, 0.5 * (start + end))))
    return segments
