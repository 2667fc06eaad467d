"""Two-level voltage-source inverter: switching states and centre-aligned PWM.

Switching state index = 4*S_a + 2*S_b + S_c (1 = upper switch on). Voltages are
amplitude-invariant alpha-beta components: an active vector has magnitude
2/3 * u_dc; states 0 (000) and 7 (111) give zero.
"""

from __future__ import annotations

import math

from firmware_model.jit import kernel

SQRT3 = math.sqrt(3.0)

Edges = tuple[float, float, float, float, float, float]
"""Switch-on and switch-off instants of legs a, b, c within a PWM period, s."""
Times = tuple[float, float, float, float, float, float, float, float]
"""0, the six edges and the period, sorted (duplicates kept)."""


def vector_legs(vector: int) -> tuple[int, int, int]:
    """Leg states (S_a, S_b, S_c) of a switching state 0..7."""
    if not 0 <= vector <= 7:
        raise ValueError(f"switching state must be 0..7, got {vector!r}")
    return (vector >> 2) & 1, (vector >> 1) & 1, vector & 1


@kernel
def state_voltage(vector: int, u_dc: float) -> tuple[float, float]:
    """Kernel of :func:`vector_voltage` (no range check)."""
    s_a, s_b, s_c = (vector >> 2) & 1, (vector >> 1) & 1, vector & 1
    u_alpha = u_dc * (2.0 * s_a - s_b - s_c) / 3.0
    u_beta = u_dc * (s_b - s_c) / SQRT3
    return u_alpha, u_beta


def vector_voltage(vector: int, u_dc: float) -> tuple[float, float]:
    """Alpha-beta voltage (V) of switching state ``vector`` on DC link ``u_dc``."""
    vector_legs(vector)
    return state_voltage(int(vector), float(u_dc))


@kernel
def commutations(a: int, b: int) -> int:
    """Number of legs that change state between switching states ``a`` and ``b``."""
    return ((a ^ b) & 1) + (((a ^ b) >> 1) & 1) + (((a ^ b) >> 2) & 1)


@kernel
def pwm_edges(duty_a: float, duty_b: float, duty_c: float, period: float) -> Edges:
    """Leg x is high for ``t`` in ``[(1 - d_x) T/2, (1 + d_x) T/2]`` (duties clamped to 0..1)."""
    d_a = min(max(duty_a, 0.0), 1.0)
    d_b = min(max(duty_b, 0.0), 1.0)
    d_c = min(max(duty_c, 0.0), 1.0)
    return ((1.0 - d_a) * 0.5 * period, (1.0 + d_a) * 0.5 * period,
            (1.0 - d_b) * 0.5 * period, (1.0 + d_b) * 0.5 * period,
            (1.0 - d_c) * 0.5 * period, (1.0 + d_c) * 0.5 * period)


@kernel
def pwm_times(edges: Edges, period: float) -> Times:
    """The period's switching instants in order, with 0 and ``period`` (duplicates kept).

    Batcher's odd-even merge network (19 compare-exchanges on scalars): the values
    :func:`sorted` gives, without the list it allocates per call.
    """
    t0, t1, t2, t3 = 0.0, period, edges[0], edges[1]
    t4, t5, t6, t7 = edges[2], edges[3], edges[4], edges[5]
    t0, t1 = min(t0, t1), max(t0, t1)
    t2, t3 = min(t2, t3), max(t2, t3)
    t4, t5 = min(t4, t5), max(t4, t5)
    t6, t7 = min(t6, t7), max(t6, t7)
    t0, t2 = min(t0, t2), max(t0, t2)
    t1, t3 = min(t1, t3), max(t1, t3)
    t4, t6 = min(t4, t6), max(t4, t6)
    t5, t7 = min(t5, t7), max(t5, t7)
    t1, t2 = min(t1, t2), max(t1, t2)
    t5, t6 = min(t5, t6), max(t5, t6)
    t0, t4 = min(t0, t4), max(t0, t4)
    t1, t5 = min(t1, t5), max(t1, t5)
    t2, t6 = min(t2, t6), max(t2, t6)
    t3, t7 = min(t3, t7), max(t3, t7)
    t2, t4 = min(t2, t4), max(t2, t4)
    t3, t5 = min(t3, t5), max(t3, t5)
    t1, t2 = min(t1, t2), max(t1, t2)
    t3, t4 = min(t3, t4), max(t3, t4)
    t5, t6 = min(t5, t6), max(t5, t6)
    return (t0, t1, t2, t3, t4, t5, t6, t7)


@kernel
def segment_vector(edges: Edges, mid: float) -> int:
    """Switching state at instant ``mid`` of the period."""
    vector = 0
    if edges[0] <= mid < edges[1]:
        vector |= 4
    if edges[2] <= mid < edges[3]:
        vector |= 2
    if edges[4] <= mid < edges[5]:
        vector |= 1
    return vector
