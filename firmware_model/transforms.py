"""Amplitude-invariant Clarke/Park transforms and the inverter's switching states.

Conventions (docs/design/spec.md §1):

* Clarke with the factor 2/3 (amplitude invariant): a balanced phase current of
  amplitude ``I`` gives ``|i_alpha_beta| = I``.
* Park rotates by the *electrical* angle ``theta_el = p * theta``:
  ``d = alpha cos + beta sin``, ``q = -alpha sin + beta cos``.
* Switching state index ``4*S_a + 2*S_b + S_c`` (1 = upper switch on). An active
  vector has magnitude ``2/3 * u_dc``; states 0 (000) and 7 (111) are both the
  zero vector.

All functions take and return plain floats (no numpy), so the same source runs in
the firmware's hot path.

Examples
--------
>>> i_d, i_q = park(*clarke(1.0, -0.5, -0.5), 0.0)
>>> round(i_d, 12), round(i_q, 12)
(1.0, 0.0)
"""

from __future__ import annotations

import math

SQRT3 = math.sqrt(3.0)
"""sqrt(3), used by the Clarke transform."""

N_STATES = 8
"""Number of inverter switching states (2^3)."""


def clarke(i_a: float, i_b: float, i_c: float) -> tuple[float, float]:
    """Amplitude-invariant Clarke transform abc -> alpha-beta.

    Parameters
    ----------
    i_a, i_b, i_c : float
        Phase quantities (A or V).

    Returns
    -------
    tuple of float
        ``(alpha, beta)`` in the same unit. A zero-sequence component is dropped.
    """
    alpha = (2.0 * i_a - i_b - i_c) / 3.0
    beta = (i_b - i_c) / SQRT3
    return alpha, beta


def inverse_clarke(alpha: float, beta: float) -> tuple[float, float, float]:
    """Inverse amplitude-invariant Clarke transform alpha-beta -> abc (zero sum)."""
    a = alpha
    b = -0.5 * alpha + 0.5 * SQRT3 * beta
    c = -0.5 * alpha - 0.5 * SQRT3 * beta
    return a, b, c


def park(alpha: float, beta: float, theta_el: float) -> tuple[float, float]:
    """Park transform alpha-beta -> dq at the electrical angle ``theta_el`` (rad)."""
    c = math.cos(theta_el)
    s = math.sin(theta_el)
    return alpha * c + beta * s, -alpha * s + beta * c


def inverse_park(d: float, q: float, theta_el: float) -> tuple[float, float]:
    """Inverse Park transform dq -> alpha-beta at the electrical angle ``theta_el`` (rad)."""
    c = math.cos(theta_el)
    s = math.sin(theta_el)
    return d * c - q * s, d * s + q * c


def abc_to_dq(i_a: float, i_b: float, i_c: float, theta_el: float) -> tuple[float, float]:
    """Clarke then Park: phase quantities to dq at ``theta_el`` (rad)."""
    alpha, beta = clarke(i_a, i_b, i_c)
    return park(alpha, beta, theta_el)


def dq_to_abc(d: float, q: float, theta_el: float) -> tuple[float, float, float]:
    """Inverse Park then inverse Clarke: dq at ``theta_el`` (rad) to phase quantities."""
    alpha, beta = inverse_park(d, q, theta_el)
    return inverse_clarke(alpha, beta)


def state_index(s_a: int, s_b: int, s_c: int) -> int:
    """Switching state index ``4*S_a + 2*S_b + S_c`` of three leg states (0 or 1)."""
    for s in (s_a, s_b, s_c):
        if s not in (0, 1):
            raise ValueError(f"leg states must be 0 or 1, got {(s_a, s_b, s_c)!r}")
    return 4 * s_a + 2 * s_b + s_c


def state_legs(index: int) -> tuple[int, int, int]:
    """Leg states ``(S_a, S_b, S_c)`` of a switching state index 0..7."""
    if not 0 <= index < N_STATES:
        raise ValueError(f"switching state must be 0..7, got {index!r}")
    return (index >> 2) & 1, (index >> 1) & 1, index & 1


def commutations(from_index: int, to_index: int) -> int:
    """Number of inverter legs that change state between two switching states."""
    return (
        ((from_index ^ to_index) & 1)
        + (((from_index ^ to_index) >> 1) & 1)
        + (((from_index ^ to_index) >> 2) & 1)
    )


def state_voltage(index: int, u_dc: float) -> tuple[float, float]:
    """alpha-beta voltage (V) of one switching state at DC-link voltage ``u_dc`` (V).

    Phase-to-neutral voltage of leg x is ``u_dc * (S_x - (S_a + S_b + S_c) / 3)``;
    active vectors have magnitude ``2/3 * u_dc``.
    """
    s_a, s_b, s_c = state_legs(index)
    u_alpha = u_dc * (2.0 * s_a - s_b - s_c) / 3.0
    u_beta = u_dc * (s_b - s_c) / SQRT3
    return u_alpha, u_beta


def state_voltages(u_dc: float) -> tuple[tuple[float, float], ...]:
    """alpha-beta voltages (V) of all 8 switching states, indexed by state."""
    return tuple(state_voltage(k, u_dc) for k in range(N_STATES))
