"""Taylor discrete model of the PMSM (paper eq. (10)) over one sampling step.

Continuous model (docs/design/spec.md §1, physical signs)::

    L_d di_d/dt = u_d - R i_d + p w L_q i_q
    L_q di_q/dt = u_q - R i_q - p w L_d i_d - p w psi_p
    J   dw/dt   = k_t i_q - B w - T_l
        dth/dt  = w                       (T_l constant over the step)

Discrete model with step ``T``: 1st-order Taylor for the currents, 2nd order for
the speed and 3rd order for the position, so the input voltage reaches every
state in one step (direct feed-through, paper §II)::

    i_d+ = i_d + T a_d
    i_q+ = i_q + T a_q
    w+   = w + T a_w + T^2/2 j_w
    th+  = th + T w + T^2/2 a_w + T^3/6 j_w
    with a_w = dw/dt and j_w = d^2w/dt^2 = (k_t a_q - B a_w) / J.

The alpha-beta voltage held over the step is rotated into dq with the Park angle
at mid-step, ``theta_el = p (th + T w / 2)``, since u_dq rotates while the
inverter holds u_alpha_beta.

State layout everywhere: ``x = (i_d, i_q, omega, theta, t_load)`` in
(A, A, rad/s, rad, N*m); ``theta`` is the multi-turn mechanical angle.

The kernels take and return plain floats and tuples (hot path; numba-friendly).

Examples
--------
>>> from firmware_model.config import MotorModel
>>> m = MotorModel(r_s=0.12, l_d=3.3e-4, l_q=3.3e-4, psi_p=0.07 / 7.5, p=5,
...                j_rotor=5.88e-4, b_visc=1e-4)
>>> mp = model_params(m, 25e-6)
>>> x1 = predict_state((0.0, 0.0, 0.0, 0.0, 0.0), 0.0, 10.0, mp)
>>> round(x1[1], 6)   # i_q after 25 us with u_q ~ 10 V (rotor at theta = 0)
0.757576
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from firmware_model.jit import kernel

if TYPE_CHECKING:
    from firmware_model.config import MotorModel

ModelParams = tuple[float, float, float, float, float, float, float, float, float]
"""``(r_s, l_d, l_q, psi_p, p, j_rotor, b_visc, k_t, dt)`` as floats (SI)."""

State = tuple[float, float, float, float, float]
"""``(i_d, i_q, omega, theta, t_load)`` in (A, A, rad/s, rad, N*m)."""

I_D, I_Q, OMEGA, THETA, T_LOAD = 0, 1, 2, 3, 4
"""Indices into :data:`State`."""


def model_params(motor: MotorModel, dt: float) -> ModelParams:
    """Pack the motor model and the step ``dt`` (s) into the kernels' float tuple."""
    return (
        float(motor.r_s),
        float(motor.l_d),
        float(motor.l_q),
        float(motor.psi_p),
        float(motor.p),
        float(motor.j_rotor),
        float(motor.b_visc),
        float(motor.k_t),
        float(dt),
    )


@kernel
def voltage_sensitivities(mp: ModelParams) -> tuple[float, float, float, float]:
    """How the step's dq voltage moves the predicted states.

    Returns
    -------
    tuple of float
        ``(g_d, g_q, g_omega, g_theta)``: ``d i_d+/d u_d = T/L_d`` (A/V),
        ``d i_q+/d u_q = T/L_q`` (A/V), ``d w+/d u_q = T^2 k_t/(2 J L_q)``
        (rad/s/V) and ``d th+/d u_q = T^3 k_t/(6 J L_q)`` (rad/V).
    """
    _r, l_d, l_q, _psi, _p, j, _b, k_t, dt = mp
    g_q = dt / l_q
    return dt / l_d, g_q, 0.5 * dt * k_t / j * g_q, dt * dt * k_t / (6.0 * j) * g_q


@kernel
def mid_step_angle(theta: float, omega: float, mp: ModelParams) -> float:
    """Electrical Park angle at mid-step ``p (theta + T omega / 2)`` (rad)."""
    return mp[4] * (theta + 0.5 * mp[8] * omega)


@kernel
def dq_voltage(u_alpha: float, u_beta: float, theta: float, omega: float,
               mp: ModelParams) -> tuple[float, float]:
    """``(u_d, u_q)`` (V) of the alpha-beta voltage held over the step, rotated at the
    mid-step Park angle of ``(theta, omega)`` (:func:`mid_step_angle`)."""
    ang = mid_step_angle(theta, omega, mp)
    c = math.cos(ang)
    s = math.sin(ang)
    return u_alpha * c + u_beta * s, -u_alpha * s + u_beta * c


@kernel
def taylor_step(x: State, u_d: float, u_q: float, mp: ModelParams) -> State:
    """One Taylor step of the model (module doc) with the dq voltage ``(u_d, u_q)`` (V).

    The one place the discrete model's arithmetic lives: :func:`predict_state`,
    :func:`free_response`, the EKF's prediction
    (:func:`firmware_model.ekf.predict_with_jacobian`) and the MPC's cost all use it.
    """
    i_d, i_q, w, th, tl = x
    r, l_d, l_q, psi, p, j, b, k_t, dt = mp
    a_d = (u_d - r * i_d + p * w * l_q * i_q) / l_d
    a_q = (u_q - r * i_q - p * w * (l_d * i_d + psi)) / l_q
    a_w = (k_t * i_q - b * w - tl) / j
    j_w = (k_t * a_q - b * a_w) / j
    h2 = 0.5 * dt * dt
    return (
        i_d + dt * a_d,
        i_q + dt * a_q,
        w + dt * a_w + h2 * j_w,
        th + dt * w + h2 * a_w + h2 * dt / 3.0 * j_w,
        tl,
    )


@kernel
def predict_state(x: State, u_alpha: float, u_beta: float, mp: ModelParams) -> State:
    """One Taylor step of the model with ``u_alpha_beta`` (V) held over the step.

    Parameters
    ----------
    x : State
        State at the start of the step.
    u_alpha, u_beta : float
        Stator voltage in the stationary frame, V.
    mp : ModelParams
        From :func:`model_params`.

    Returns
    -------
    State
        State at the end of the step (``t_load`` unchanged).
    """
    u_d, u_q = dq_voltage(u_alpha, u_beta, x[3], x[2], mp)
    return taylor_step(x, u_d, u_q, mp)


@kernel
def free_response(x: State, mp: ModelParams) -> tuple[float, float, float, float]:
    """Prediction of ``(i_d, i_q, omega, theta)`` after one step with zero voltage.

    The model is affine in ``(u_d, u_q)``: the prediction for a candidate voltage is
    this free response plus :func:`voltage_sensitivities` times the voltage.
    """
    i_d, i_q, w, th, _tl = taylor_step(x, 0.0, 0.0, mp)
    return i_d, i_q, w, th
