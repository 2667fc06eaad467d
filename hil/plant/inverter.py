"""Two-level voltage-source inverter: switching states and centre-aligned PWM.

Switching state index = 4*S_a + 2*S_b + S_c (1 = upper switch on). Voltages are
amplitude-invariant alpha-beta components: an active vector has magnitude
2/3 * u_dc; states 0 (000) and 7 (111) give zero.
"""

from __future__ import annotations

import itertools
import math

SQRT3 = math.sqrt(3.0)


def vector_legs(vector: int) -> tuple[int, int, int]:
    """Leg states (S_a, S_b, S_c) of a switching state 0..7."""
    if not 0 <= vector <= 7:
        raise ValueError(f"switching state must be 0..7, got {vector!r}")
    return (vector >> 2) & 1, (vector >> 1) & 1, vector & 1


def vector_voltage(vector: int, u_dc: float) -> tuple[float, float]:
    """Alpha-beta voltage (V) of switching state ``vector`` on DC link ``u_dc``."""
    s_a, s_b, s_c = vector_legs(vector)
    u_alpha = u_dc * (2.0 * s_a - s_b - s_c) / 3.0
    u_beta = u_dc * (s_b - s_c) / SQRT3
    return u_alpha, u_beta


def commutations(a: int, b: int) -> int:
    """Number of legs that change state between switching states ``a`` and ``b``."""
    return ((a ^ b) & 1) + (((a ^ b) >> 1) & 1) + (((a ^ b) >> 2) & 1)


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
    edges = []
    for duty in (duty_a, duty_b, duty_c):
        d = min(max(duty, 0.0), 1.0)
        edges.append(((1.0 - d) * 0.5 * period, (1.0 + d) * 0.5 * period))
    times = sorted({0.0, period, *(e for pair in edges for e in pair)})
    segments: list[tuple[float, int]] = []
    for start, end in itertools.pairwise(times):
        if end - start <= 0.0:
            continue
        mid = 0.5 * (start + end)
        vector = 0
        for bit, (on, off) in zip((4, 2, 1), edges, strict=True):
            if on <= mid < off:
                vector |= bit
        segments.append((end - start, vector))
    return segments
