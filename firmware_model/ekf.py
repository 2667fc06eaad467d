"""Extended Kalman filter over x = [i_d, i_q, omega, theta, t_load] (paper §III).

* Process model: the Taylor discrete model of :mod:`firmware_model.predictor`
  with the voltage actually applied over the step; ``t_load`` is a random walk.
* Jacobian ``F = df/dx`` at the corrected estimate, covariance
  ``P- = F P F^T + Q`` and gain ``K = P- H^T (H P- H^T + R)^-1`` are all
  recomputed every step (not a fixed-gain filter).
* Measurement ``y = [i_d, i_q, theta]`` (``H`` picks states 0, 1, 3): the dq
  currents from the phase currents via Park with the measured angle, and the
  unwrapped encoder angle. Speed and load are not measured.

The covariance is symmetric and stored as its upper triangle, 15 floats in
row-major order::

    P = (p00, p01, p02, p03, p04, p11, p12, p13, p14, p22, p23, p24, p33, p34, p44)

The kernels (:func:`predict_with_jacobian`, :func:`propagate_covariance`,
:func:`correct`) use plain floats; the firmware's step kernels call them on their
workspace (:mod:`firmware_model.workspace`).

Examples
--------
>>> from firmware_model.config import EkfTuning, MotorModel
>>> from firmware_model.predictor import model_params
>>> m = MotorModel(r_s=0.12, l_d=3.3e-4, l_q=3.3e-4, psi_p=0.07 / 7.5, p=5,
...                j_rotor=5.88e-4, b_visc=1e-4)
>>> t = EkfTuning()
>>> P0 = initial_covariance(t)
>>> x, P = correct((0.0, 0.0, 0.0, 0.0, 0.0), P0, (0.0, 0.0, 0.0), (t.r_i, t.r_theta))
>>> x_next, F = predict_with_jacobian(x, 0.0, 0.0, model_params(m, 25e-6))
>>> x_next[2]
0.0
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from firmware_model.jit import kernel
from firmware_model.predictor import dq_voltage, taylor_step

if TYPE_CHECKING:
    from firmware_model.config import EkfTuning
    from firmware_model.predictor import ModelParams, State

Cov = tuple[
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
]
"""Upper triangle of the symmetric 5x5 covariance, row-major (see module doc)."""

Jac = tuple[
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
]
"""Rows 0..3 of ``F`` without the structural zeros ``F04 = F14 = 0``:
``(F00, F01, F02, F03, F10, F11, F12, F13, F20, .., F24, F30, .., F34)``; row 4 is e4."""

Noise = tuple[float, float, float, float]
"""Process-noise variances per step ``(q_i, q_omega, q_theta, q_t_load)``."""


@kernel
def cov_from_diag(d0: float, d1: float, d2: float, d3: float, d4: float) -> Cov:
    """A diagonal covariance in the packed layout."""
    z = 0.0
    return (d0, z, z, z, z, d1, z, z, z, d2, z, z, d3, z, d4)


@kernel
def predict_with_jacobian(
    x: State, u_alpha: float, u_beta: float, mp: ModelParams
) -> tuple[State, Jac]:
    """Predicted state and the Jacobian ``F = df/dx`` of the Taylor model.

    The state is :func:`firmware_model.predictor.predict_state`'s; the
    Jacobian includes the dependence of the mid-step Park angle
    ``p (theta + T omega / 2)`` on ``theta`` and ``omega``.

    Parameters
    ----------
    x : State
        Corrected state at the start of the step.
    u_alpha, u_beta : float
        Voltage applied over the step, V.
    mp : ModelParams
        Model parameters and step.
    """
    i_d, i_q, w, th, _tl = x
    r, l_d, l_q, psi, p, j, b, k_t, dt = mp
    u_d, u_q = dq_voltage(u_alpha, u_beta, th, w, mp)
    x_next = taylor_step(x, u_d, u_q, mp)
    flux_d = l_d * i_d + psi
    h2 = 0.5 * dt * dt
    h3 = h2 * dt / 3.0
    # partial derivatives of a_d, a_q (d u_d/d th = p u_q, d u_q/d th = -p u_d)
    dad_id = -r / l_d
    dad_iq = p * w * l_q / l_d
    dad_w = (p * l_q * i_q + 0.5 * dt * p * u_q) / l_d
    dad_th = p * u_q / l_d
    daq_id = -p * w * l_d / l_q
    daq_iq = -r / l_q
    daq_w = (-p * flux_d - 0.5 * dt * p * u_d) / l_q
    daq_th = -p * u_d / l_q
    # a_w: d/d i_q = k_t/J, d/d w = -B/J, d/d t_load = -1/J
    kj = k_t / j
    daw_w = -b / j
    daw_tl = -1.0 / j
    # j_w = (k_t a_q - B a_w) / J
    djw_id = kj * daq_id
    djw_iq = kj * daq_iq + daw_w * kj
    djw_w = kj * daq_w + daw_w * daw_w
    djw_th = kj * daq_th
    djw_tl = daw_w * daw_tl
    jac: Jac = (
        1.0 + dt * dad_id,
        dt * dad_iq,
        dt * dad_w,
        dt * dad_th,
        dt * daq_id,
        1.0 + dt * daq_iq,
        dt * daq_w,
        dt * daq_th,
        h2 * djw_id,
        dt * kj + h2 * djw_iq,
        1.0 + dt * daw_w + h2 * djw_w,
        h2 * djw_th,
        dt * daw_tl + h2 * djw_tl,
        h3 * djw_id,
        h2 * kj + h3 * djw_iq,
        dt + h2 * daw_w + h3 * djw_w,
        1.0 + h3 * djw_th,
        h2 * daw_tl + h3 * djw_tl,
    )
    return x_next, jac


@kernel
def propagate_covariance(P: Cov, F: Jac, q: Noise) -> Cov:
    """``F P F^T + Q`` exploiting ``F04 = F14 = 0`` and ``F4 = e4``; result symmetric.

    Parameters
    ----------
    P : Cov
        Corrected covariance.
    F : Jac
        From :func:`predict_with_jacobian`.
    q : Noise
        ``(q_i, q_omega, q_theta, q_t_load)``, added to the diagonal
        (``q_i`` to both currents).
    """
    p00, p01, p02, p03, p04, p11, p12, p13, p14, p22, p23, p24, p33, p34, p44 = P
    (f00, f01, f02, f03, f10, f11, f12, f13,
     f20, f21, f22, f23, f24, f30, f31, f32, f33, f34) = F  # fmt: skip
    # M = F P, rows 0..3 (row 4 of F P is P's row 4)
    m00 = f00 * p00 + f01 * p01 + f02 * p02 + f03 * p03
    m01 = f00 * p01 + f01 * p11 + f02 * p12 + f03 * p13
    m02 = f00 * p02 + f01 * p12 + f02 * p22 + f03 * p23
    m03 = f00 * p03 + f01 * p13 + f02 * p23 + f03 * p33
    m04 = f00 * p04 + f01 * p14 + f02 * p24 + f03 * p34
    m10 = f10 * p00 + f11 * p01 + f12 * p02 + f13 * p03
    m11 = f10 * p01 + f11 * p11 + f12 * p12 + f13 * p13
    m12 = f10 * p02 + f11 * p12 + f12 * p22 + f13 * p23
    m13 = f10 * p03 + f11 * p13 + f12 * p23 + f13 * p33
    m14 = f10 * p04 + f11 * p14 + f12 * p24 + f13 * p34
    m20 = f20 * p00 + f21 * p01 + f22 * p02 + f23 * p03 + f24 * p04
    m21 = f20 * p01 + f21 * p11 + f22 * p12 + f23 * p13 + f24 * p14
    m22 = f20 * p02 + f21 * p12 + f22 * p22 + f23 * p23 + f24 * p24
    m23 = f20 * p03 + f21 * p13 + f22 * p23 + f23 * p33 + f24 * p34
    m24 = f20 * p04 + f21 * p14 + f22 * p24 + f23 * p34 + f24 * p44
    m30 = f30 * p00 + f31 * p01 + f32 * p02 + f33 * p03 + f34 * p04
    m31 = f30 * p01 + f31 * p11 + f32 * p12 + f33 * p13 + f34 * p14
    m32 = f30 * p02 + f31 * p12 + f32 * p22 + f33 * p23 + f34 * p24
    m33 = f30 * p03 + f31 * p13 + f32 * p23 + f33 * p33 + f34 * p34
    m34 = f30 * p04 + f31 * p14 + f32 * p24 + f33 * p34 + f34 * p44
    q_i, q_w, q_th, q_tl = q
    # (F P) F^T, upper triangle
    return (
        m00 * f00 + m01 * f01 + m02 * f02 + m03 * f03 + q_i,
        m00 * f10 + m01 * f11 + m02 * f12 + m03 * f13,
        m00 * f20 + m01 * f21 + m02 * f22 + m03 * f23 + m04 * f24,
        m00 * f30 + m01 * f31 + m02 * f32 + m03 * f33 + m04 * f34,
        m04,
        m10 * f10 + m11 * f11 + m12 * f12 + m13 * f13 + q_i,
        m10 * f20 + m11 * f21 + m12 * f22 + m13 * f23 + m14 * f24,
        m10 * f30 + m11 * f31 + m12 * f32 + m13 * f33 + m14 * f34,
        m14,
        m20 * f20 + m21 * f21 + m22 * f22 + m23 * f23 + m24 * f24 + q_w,
        m20 * f30 + m21 * f31 + m22 * f32 + m23 * f33 + m24 * f34,
        m24,
        m30 * f30 + m31 * f31 + m32 * f32 + m33 * f33 + m34 * f34 + q_th,
        m34,
        p44 + q_tl,
    )


@kernel
def bridge(  # noqa: PLR0917  (positional kernel)
    x: State, P: Cov, u_a: float, u_b: float, mp: ModelParams, q: Noise, periods: int
) -> tuple[State, Cov]:
    """Predict ``x`` and ``P`` over ``periods`` control periods without a measurement.

    The time base's answer to a counter gap: measurements lost on the link leave the
    estimate to run open loop, with the alpha-beta voltage ``(u_a, u_b)`` the power stage
    holds meanwhile (the last command), as a drive keeps time by its own timer.
    """
    for _ in range(periods):
        x, F = predict_with_jacobian(x, u_a, u_b, mp)
        P = propagate_covariance(P, F, q)
    return x, P


@kernel
def correct(
    x: State, P: Cov, y: tuple[float, float, float], r: tuple[float, float]
) -> tuple[State, Cov]:
    """Measurement update with ``y = (i_d, i_q, theta)`` (A, A, rad).

    ``S = H P H^T + R`` (3x3, symmetric) is inverted through its adjugate,
    ``K = P H^T S^-1`` and ``P+ = P - K H P`` (upper triangle only, so symmetric).

    Parameters
    ----------
    x, P : State, Cov
        Predicted state and covariance.
    y : tuple of float
        ``(i_d, i_q, theta)``: measured dq currents (A) and unwrapped mechanical
        angle (rad).
    r : tuple of float
        ``(r_i, r_theta)``: measurement-noise variances, A^2 and rad^2.
    """
    y_id, y_iq, y_theta = y
    r_i, r_theta = r
    p00, p01, p02, p03, p04, p11, p12, p13, p14, p22, p23, p24, p33, p34, p44 = P
    s00 = p00 + r_i
    s01 = p01
    s02 = p03
    s11 = p11 + r_i
    s12 = p13
    s22 = p33 + r_theta
    c00 = s11 * s22 - s12 * s12
    c01 = s02 * s12 - s01 * s22
    c02 = s01 * s12 - s02 * s11
    c11 = s00 * s22 - s02 * s02
    c12 = s01 * s02 - s00 * s12
    c22 = s00 * s11 - s01 * s01
    inv_det = 1.0 / (s00 * c00 + s01 * c01 + s02 * c02)
    v00 = c00 * inv_det
    v01 = c01 * inv_det
    v02 = c02 * inv_det
    v11 = c11 * inv_det
    v12 = c12 * inv_det
    v22 = c22 * inv_det
    # K row i = (P_i0, P_i1, P_i3) S^-1
    k00 = p00 * v00 + p01 * v01 + p03 * v02
    k01 = p00 * v01 + p01 * v11 + p03 * v12
    k02 = p00 * v02 + p01 * v12 + p03 * v22
    k10 = p01 * v00 + p11 * v01 + p13 * v02
    k11 = p01 * v01 + p11 * v11 + p13 * v12
    k12 = p01 * v02 + p11 * v12 + p13 * v22
    k20 = p02 * v00 + p12 * v01 + p23 * v02
    k21 = p02 * v01 + p12 * v11 + p23 * v12
    k22 = p02 * v02 + p12 * v12 + p23 * v22
    k30 = p03 * v00 + p13 * v01 + p33 * v02
    k31 = p03 * v01 + p13 * v11 + p33 * v12
    k32 = p03 * v02 + p13 * v12 + p33 * v22
    k40 = p04 * v00 + p14 * v01 + p34 * v02
    k41 = p04 * v01 + p14 * v11 + p34 * v12
    k42 = p04 * v02 + p14 * v12 + p34 * v22
    i_d, i_q, w, th, tl = x
    e0 = y_id - i_d
    e1 = y_iq - i_q
    e2 = y_theta - th
    x_c = (
        i_d + k00 * e0 + k01 * e1 + k02 * e2,
        i_q + k10 * e0 + k11 * e1 + k12 * e2,
        w + k20 * e0 + k21 * e1 + k22 * e2,
        th + k30 * e0 + k31 * e1 + k32 * e2,
        tl + k40 * e0 + k41 * e1 + k42 * e2,
    )
    # P+ = P - K (H P); (H P) rows are P's rows 0, 1, 3
    P_c: Cov = (
        p00 - (k00 * p00 + k01 * p01 + k02 * p03),
        p01 - (k00 * p01 + k01 * p11 + k02 * p13),
        p02 - (k00 * p02 + k01 * p12 + k02 * p23),
        p03 - (k00 * p03 + k01 * p13 + k02 * p33),
        p04 - (k00 * p04 + k01 * p14 + k02 * p34),
        p11 - (k10 * p01 + k11 * p11 + k12 * p13),
        p12 - (k10 * p02 + k11 * p12 + k12 * p23),
        p13 - (k10 * p03 + k11 * p13 + k12 * p33),
        p14 - (k10 * p04 + k11 * p14 + k12 * p34),
        p22 - (k20 * p02 + k21 * p12 + k22 * p23),
        p23 - (k20 * p03 + k21 * p13 + k22 * p33),
        p24 - (k20 * p04 + k21 * p14 + k22 * p34),
        p33 - (k30 * p03 + k31 * p13 + k32 * p33),
        p34 - (k30 * p04 + k31 * p14 + k32 * p34),
        p44 - (k40 * p04 + k41 * p14 + k42 * p34),
    )
    return x_c, P_c


def unpack_cov(P: Cov) -> list[list[float]]:
    """The full symmetric 5x5 matrix (row lists) of a packed covariance."""
    idx = ((0, 1, 2, 3, 4), (1, 5, 6, 7, 8), (2, 6, 9, 10, 11), (3, 7, 10, 12, 13),
           (4, 8, 11, 13, 14))  # fmt: skip
    return [[P[k] for k in row] for row in idx]


def initial_covariance(tuning: EkfTuning) -> Cov:
    """Start-up covariance: currents and angle as measured, speed and load unknown."""
    return cov_from_diag(10.0 * tuning.r_i, 10.0 * tuning.r_i, 1.0, 10.0 * tuning.r_theta, 0.1)
