"""Centre-aligned space-vector PWM: alpha-beta voltage -> three 12-bit duty codes.

Min-max (symmetric) zero-sequence injection: the phase voltages are shifted by
``-(max + min)/2`` and mapped to duties ``d_x = 1/2 + u_x / u_dc`` (clamped to
[0, 1]), then quantised to codes ``round(d * 4095)``. The linear range is
``|u_alpha_beta| <= u_dc / sqrt(3)``.

In a centre-aligned period ``T`` leg x is high for ``t`` in
``[(1 - d) T/2, (1 + d) T/2]``, so the period starts and ends in the middle of the
zero vector 000 (where the currents are sampled). Over one period the mean pole
voltage is ``d_x u_dc`` and the mean alpha-beta voltage is
``u_dc * clarke(d_a, d_b, d_c)`` (:func:`mean_voltage`).

Examples
--------
>>> codes = modulate(10.0, 0.0, 48.0)
>>> u_alpha, u_beta = mean_voltage(codes, 48.0)
>>> abs(u_alpha - 10.0) < 48.0 / 4095, abs(u_beta) < 48.0 / 4095
(True, True)
"""

from __future__ import annotations

import math

from firmware_model.jit import kernel
from firmware_model.signals import DUTY_CODE_MAX

_SQRT3 = math.sqrt(3.0)


@kernel
def duties(u_alpha: float, u_beta: float, u_dc: float) -> tuple[float, float, float]:
    """Continuous duties (0..1) of legs a, b, c for the mean voltage ``u_alpha_beta`` (V)."""
    u_a = u_alpha
    u_b = -0.5 * u_alpha + 0.5 * _SQRT3 * u_beta
    u_c = -0.5 * u_alpha - 0.5 * _SQRT3 * u_beta
    u_off = -0.5 * (max(u_a, u_b, u_c) + min(u_a, u_b, u_c))
    inv = 1.0 / u_dc
    return (
        min(1.0, max(0.0, 0.5 + (u_a + u_off) * inv)),
        min(1.0, max(0.0, 0.5 + (u_b + u_off) * inv)),
        min(1.0, max(0.0, 0.5 + (u_c + u_off) * inv)),
    )


@kernel
def modulate(u_alpha: float, u_beta: float, u_dc: float) -> tuple[int, int, int]:
    """Duty codes 0..4095 for the mean voltage ``u_alpha_beta`` (V) at ``u_dc`` (V)."""
    d_a, d_b, d_c = duties(u_alpha, u_beta, u_dc)
    full = DUTY_CODE_MAX
    return round(d_a * full), round(d_b * full), round(d_c * full)


@kernel
def mean_voltage(codes: tuple[int, int, int], u_dc: float) -> tuple[float, float]:
    """Mean alpha-beta voltage (V) over one period of the duty codes ``(a, b, c)``."""
    scale = u_dc / DUTY_CODE_MAX
    d_a, d_b, d_c = codes
    return (
        scale * (2.0 * d_a - d_b - d_c) / 3.0,
        scale * (d_b - d_c) / _SQRT3,
    )


@kernel
def limit_voltage(u_d: float, u_q: float, u_max: float) -> tuple[float, float, bool]:
    """Scale ``(u_d, u_q)`` down to magnitude ``u_max`` (V); also return whether it was limited."""
    mag2 = u_d * u_d + u_q * u_q
    if mag2 <= u_max * u_max:
        return u_d, u_q, False
    k = u_max / math.sqrt(mag2)
    return u_d * k, u_q * k, True
