"""FCS-MPC: one-step prediction over the 7 distinct inverter vectors, cost (17)-(21).

Cost of candidate ``j`` (predictions at ``t_{k+1}``, references at ``t_{k+1}``)::

    G_j = w1 (theta_ref - theta_j)^2 + w2 (omega_ref - omega_j)^2
        + w3 (i_L + i_B + i_dyn - i_qj)^2 + w4 i_dj^2 + f_lim(i_dj, i_qj)

    i_L = T_l_hat / k_t,  i_B = B omega_hat / k_t,  i_dyn = J alpha_ref / k_t
    f_lim = +inf if i_dj^2 + i_qj^2 > i_max^2 else 0

The model is affine in the candidate's dq voltage (see
:func:`firmware_model.predictor.free_response`), so each candidate costs a few
multiplications. 000 and 111 are one vector: when it wins, the state with the
fewest commutations from the previous one is returned. If every candidate breaks
``i_max``, the one with the smallest predicted ``|i|`` is returned (cost +inf);
there is always a vector.

Position variant (:func:`select_position`, Fig. 1): all four terms. Speed variant
(:func:`select_speed`, Fig. 2): ``w1 = 0`` and no position prediction; the caller
forms ``omega_ref`` from the P position controller.

Candidate order (ties go to the first): states 0, 1, 2, 3, 4, 5, 6.

Examples
--------
>>> from firmware_model.config import MotorModel
>>> from firmware_model.predictor import model_params
>>> m = MotorModel(r_s=0.12, l_d=3.3e-4, l_q=3.3e-4, psi_p=0.07 / 7.5, p=5,
...                j_rotor=5.88e-4, b_visc=1e-4)
>>> mp = model_params(m, 25e-6)
>>> select_position((0.0,) * 5, (0.0, 0.0, 0.0), 0, mp, (1e4, 2e-4, 5e-6, 3e-6), 40.0, 48.0)
(0, 0.0)
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from firmware_model.jit import kernel
from firmware_model.predictor import free_response, mid_step_angle, voltage_sensitivities

if TYPE_CHECKING:
    from firmware_model.predictor import ModelParams, State

_SQRT3 = math.sqrt(3.0)

CostTerms = tuple[float, float, float, float, float, float, float, float, float]
"""The candidate-independent part of cost (17), from :func:`cost_terms`:
``(f_d, f_q, g_d, g_q, e_th0, g_th, e_w0, g_w, e_i0)`` -- the free response of the
currents (A), the voltage sensitivities (A/V, A/V, rad/V, rad/s/V) and the position,
speed and current errors at zero voltage (rad, rad/s, A)."""


@kernel
def zero_vector_state(prev_vector: int) -> int:
    """000 (state 0) or 111 (state 7), whichever needs fewer commutations from ``prev_vector``."""
    ones = (prev_vector & 1) + ((prev_vector >> 1) & 1) + ((prev_vector >> 2) & 1)
    return 7 if ones >= 2 else 0


@kernel
def candidate_dq_voltages(
    theta: float, omega: float, mp: ModelParams, u_dc: float
) -> tuple[tuple[float, float], ...]:
    """dq voltages (V) of states 0..6 at the mid-step Park angle of ``(theta, omega)``.

    State 7 equals state 0. Opposite vectors (4/3, 6/1, 2/5) share one rotation.
    """
    ang = mid_step_angle(theta, omega, mp)
    c = math.cos(ang)
    s = math.sin(ang)
    v = 2.0 / 3.0 * u_dc
    hv = 0.5 * v
    rv = 0.5 * _SQRT3 * v
    # vector of state 4 (100) at 0 deg, 6 (110) at 60 deg, 2 (010) at 120 deg
    ud4 = v * c
    uq4 = -v * s
    ud6 = hv * c + rv * s
    uq6 = -hv * s + rv * c
    ud2 = -hv * c + rv * s
    uq2 = hv * s + rv * c
    return (
        (0.0, 0.0),
        (-ud6, -uq6),
        (ud2, uq2),
        (-ud4, -uq4),
        (ud4, uq4),
        (-ud2, -uq2),
        (ud6, uq6),
    )


@kernel
def cost_terms(x: State, refs: tuple[float, float, float], mp: ModelParams) -> CostTerms:
    """What cost (17) of every candidate shares: the prediction at zero voltage (the model
    is affine in the voltage, :func:`~firmware_model.predictor.free_response`), its
    sensitivities and the errors against ``refs = (theta_ref, omega_ref, alpha_ref)``."""
    _i_d, _i_q, w, _th, tl = x
    _r, _l_d, _l_q, _psi, _p, j, b, k_t, _dt = mp
    theta_ref, omega_ref, alpha_ref = refs
    f_d, f_q, f_w, f_th = free_response(x, mp)
    g_d, g_q, g_w, g_th = voltage_sensitivities(mp)
    e_i0 = (tl + b * w + j * alpha_ref) / k_t - f_q
    return f_d, f_q, g_d, g_q, theta_ref - f_th, g_th, omega_ref - f_w, g_w, e_i0


@kernel
def candidate_cost(terms: CostTerms, weights: tuple[float, float, float, float],
                   u_d: float, u_q: float, i_max2: float) -> tuple[float, float]:
    """``(cost (17), |i|^2 A^2)`` of the candidate dq voltage ``(u_d, u_q)``; the cost is
    +inf when ``|i|^2`` exceeds ``i_max2`` (the limit term (21)). ``w1 = 0``: the speed
    variant (the position term adds an exact zero)."""
    f_d, f_q, g_d, g_q, e_th0, g_th, e_w0, g_w, e_i0 = terms
    w1, w2, w3, w4 = weights
    i_dj = f_d + g_d * u_d
    i_qj = f_q + g_q * u_q
    i2 = i_dj * i_dj + i_qj * i_qj
    if i2 > i_max2:
        return math.inf, i2
    e_th = e_th0 - g_th * u_q
    e_w = e_w0 - g_w * u_q
    e_i = e_i0 - g_q * u_q
    return w1 * e_th * e_th + w2 * e_w * e_w + w3 * e_i * e_i + w4 * i_dj * i_dj, i2


@kernel
def _select(  # noqa: PLR0917  (positional float kernel, numba-friendly)
    x: State,
    refs: tuple[float, float, float],
    prev_vector: int,
    mp: ModelParams,
    weights: tuple[float, float, float, float],
    i_max: float,
    u_dc: float,
) -> tuple[int, float]:
    """The argmin of :func:`candidate_cost` over states 0..6 (000 as 000 or 111)."""
    terms = cost_terms(x, refs, mp)
    i_max2 = i_max * i_max
    best = -1
    best_cost = math.inf
    fallback = 0
    fallback_i2 = math.inf
    for idx, (u_d, u_q) in enumerate(candidate_dq_voltages(x[3], x[2], mp, u_dc)):
        cost, i2 = candidate_cost(terms, weights, u_d, u_q, i_max2)
        if i2 > i_max2:
            if i2 < fallback_i2:
                fallback_i2 = i2
                fallback = idx
            continue
        if cost < best_cost:
            best_cost = cost
            best = idx
    if best < 0:
        best = fallback
        best_cost = math.inf
    if best == 0:
        best = zero_vector_state(prev_vector)
    return best, best_cost


@kernel
def select_position(  # noqa: PLR0917  (positional float kernel, numba-friendly)
    x: State,
    refs: tuple[float, float, float],
    prev_vector: int,
    mp: ModelParams,
    weights: tuple[float, float, float, float],
    i_max: float,
    u_dc: float,
) -> tuple[int, float]:
    """Full FCS-MPC position control: the switching state minimising cost (17).

    Parameters
    ----------
    x : State
        State at the start of the optimised interval (A, A, rad/s, rad, N*m).
    refs : tuple of float
        ``(theta_ref, omega_ref, alpha_ref)`` at the end of the interval
        (rad, rad/s, rad/s^2).
    prev_vector : int
        Switching state applied before the optimised interval (0..7).
    mp : ModelParams
        Model parameters and step.
    weights : tuple of float
        ``(w1, w2, w3, w4)`` in 1/rad^2, s^2/rad^2, 1/A^2, 1/A^2 (cost is unitless).
    i_max : float
        Current limit of (21), A.
    u_dc : float
        DC-link voltage, V.

    Returns
    -------
    tuple
        ``(state 0..7, winning cost)``; cost +inf when no candidate respects ``i_max``.
    """
    return _select(x, refs, prev_vector, mp, weights, i_max, u_dc)


@kernel
def select_speed(  # noqa: PLR0917  (positional float kernel, numba-friendly)
    x: State,
    refs: tuple[float, float],
    prev_vector: int,
    mp: ModelParams,
    weights: tuple[float, float, float],
    i_max: float,
    u_dc: float,
) -> tuple[int, float]:
    """FCS-MPC speed control (P+MPC): cost (17) without the position term.

    Parameters
    ----------
    x : State
        State at the start of the optimised interval.
    refs : tuple of float
        ``(omega_ref, alpha_ref)`` for the end of the interval (rad/s, rad/s^2);
        ``omega_ref`` already includes the P position correction.
    prev_vector : int
        Switching state applied before the optimised interval (0..7).
    mp : ModelParams
        Model parameters and step.
    weights : tuple of float
        ``(w2, w3, w4)``.
    i_max, u_dc : float
        Current limit (A) and DC-link voltage (V).

    Returns
    -------
    tuple
        ``(state 0..7, winning cost)``; cost +inf when no candidate respects ``i_max``.
    """
    omega_ref, alpha_ref = refs
    w2, w3, w4 = weights
    return _select(x, (0.0, omega_ref, alpha_ref), prev_vector, mp, (0.0, w2, w3, w4),
                   i_max, u_dc)
