"""Test oracle: a straightforward numpy EKF + FCS-MPC step (not part of the product).

Array-based and written for clarity, not speed (each small numpy call costs ~1 us):
5x5 matrices, ``F @ P @ F.T``, ``np.linalg.solve`` for the gain, all 8 candidate
predictions stacked. It computes the same mathematics as the scalar hot path
(:mod:`firmware_model.ekf`, :mod:`firmware_model.mpc`), so the two agree to
rounding (~1e-9); the benchmark uses it as its baseline and the tests as a
cross-check.

Layout: ``x = [i_d, i_q, omega, theta, t_load]`` (A, A, rad/s, rad, N*m),
``P`` a full symmetric 5x5 array, ``H`` picks rows 0, 1, 3.

Example
-------
>>> from firmware_model.config import MotorModel
>>> m = MotorModel(r_s=0.12, l_d=3.3e-4, l_q=3.3e-4, psi_p=0.07 / 7.5, p=5,
...                j_rotor=5.88e-4, b_visc=1e-4)
>>> x1, F = predict_and_jacobian(np.zeros(5), np.zeros(2), m, 25e-6)
>>> F.shape
(5, 5)
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from firmware_model.config import ControllerKind, FirmwareConfig, MotorModel
from firmware_model.ramp import RampGenerator
from firmware_model.sensors import EncoderUnwrapper, currents_alpha_beta
from firmware_model.signals import FirmwareLog, GateCommand, Measurement
from firmware_model.transforms import state_voltages

Array = NDArray[np.float64]
I_D, I_Q, OMEGA, THETA, T_LOAD = 0, 1, 2, 3, 4


def _measurement_matrix() -> Array:
    h = np.zeros((3, 5))
    h[0, I_D] = h[1, I_Q] = h[2, THETA] = 1.0
    h.flags.writeable = False
    return h


H = _measurement_matrix()
"""Measurement matrix (read-only): ``y = H x = [i_d, i_q, theta]``."""


def _derivs(x: Array, u_dq: Array, motor: MotorModel) -> tuple[Array, Array, Array, Array]:
    """``(a_d, a_q, a_w, j_w)`` for state rows ``x[..., :]`` and voltages ``u_dq[..., :]``."""
    i_d, i_q, w, tl = x[..., I_D], x[..., I_Q], x[..., OMEGA], x[..., T_LOAD]
    p = float(motor.p)
    a_d = (u_dq[..., 0] - motor.r_s * i_d + p * w * motor.l_q * i_q) / motor.l_d
    a_q = (u_dq[..., 1] - motor.r_s * i_q - p * w * (motor.l_d * i_d + motor.psi_p)) / motor.l_q
    a_w = (motor.k_t * i_q - motor.b_visc * w - tl) / motor.j_rotor
    j_w = (motor.k_t * a_q - motor.b_visc * a_w) / motor.j_rotor
    return a_d, a_q, a_w, j_w


def rotation(theta_el: float) -> Array:
    """Park matrix ``[[c, s], [-s, c]]`` (alpha-beta -> dq)."""
    c, s = math.cos(theta_el), math.sin(theta_el)
    return np.array([[c, s], [-s, c]])


def taylor_step(x: Array, u_dq: Array, motor: MotorModel, dt: float) -> Array:
    """Taylor step (1st/1st/2nd/3rd order) of state rows ``x`` with dq voltages ``u_dq``."""
    a_d, a_q, a_w, j_w = _derivs(x, u_dq, motor)
    out = np.array(x, dtype=np.float64, copy=True)
    out[..., I_D] += dt * a_d
    out[..., I_Q] += dt * a_q
    out[..., OMEGA] += dt * a_w + dt**2 / 2.0 * j_w
    out[..., THETA] += dt * x[..., OMEGA] + dt**2 / 2.0 * a_w + dt**3 / 6.0 * j_w
    return out


def predict_and_jacobian(
    x: Array, u_ab: Array, motor: MotorModel, dt: float
) -> tuple[Array, Array]:
    """Predicted state and Jacobian ``df/dx`` (5x5) with ``u_ab`` held over the step."""
    p = float(motor.p)
    ang = p * (x[THETA] + 0.5 * dt * x[OMEGA])
    Rm = rotation(ang)
    u_dq = Rm @ u_ab
    x_next = taylor_step(x, u_dq, motor, dt)
    # d u_dq / d theta = p [u_q, -u_d]; d/d omega = dt/2 times that
    du_dth = p * np.array([u_dq[1], -u_dq[0]])
    i_d, i_q, w = x[I_D], x[I_Q], x[OMEGA]
    ld, lq, j, b, kt = motor.l_d, motor.l_q, motor.j_rotor, motor.b_visc, motor.k_t
    # gradients of a_d, a_q, a_w over x
    g_ad = np.array([-motor.r_s / ld, p * w * lq / ld, p * lq * i_q / ld, 0.0, 0.0])
    g_aq = np.array(
        [-p * w * ld / lq, -motor.r_s / lq, -p * (ld * i_d + motor.psi_p) / lq, 0.0, 0.0]
    )
    g_ad[THETA] += du_dth[0] / ld
    g_ad[OMEGA] += 0.5 * dt * du_dth[0] / ld
    g_aq[THETA] += du_dth[1] / lq
    g_aq[OMEGA] += 0.5 * dt * du_dth[1] / lq
    g_aw = np.array([0.0, kt / j, -b / j, 0.0, -1.0 / j])
    g_jw = (kt * g_aq - b * g_aw) / j
    F = np.eye(5)
    F[I_D] += dt * g_ad
    F[I_Q] += dt * g_aq
    F[OMEGA] += dt * g_aw + dt**2 / 2.0 * g_jw
    F[THETA, OMEGA] += dt
    F[THETA] += dt**2 / 2.0 * g_aw + dt**3 / 6.0 * g_jw
    return x_next, F


def ekf_correct(x: Array, P: Array, y: Array, R: Array) -> tuple[Array, Array]:
    """Measurement update with ``y = [i_d, i_q, theta]``; returns ``(x_c, P_c)``."""
    S = H @ P @ H.T + R
    K = np.linalg.solve(S, H @ P).T  # = P H^T S^-1 (S, P symmetric)
    x_c = x + K @ (y - H @ x)
    P_c = P - K @ H @ P
    return x_c, 0.5 * (P_c + P_c.T)


def ekf_predict(  # noqa: PLR0917
    x: Array, P: Array, u_ab: Array, Q: Array, motor: MotorModel, dt: float
) -> tuple[Array, Array]:
    """Time update ``x- = f(x, u)``, ``P- = F P F^T + Q``."""
    x_next, F = predict_and_jacobian(x, u_ab, motor, dt)
    return x_next, F @ P @ F.T + Q


def candidate_predictions(x: Array, motor: MotorModel, dt: float, u_dc: float) -> Array:
    """Predicted states (8x5) for switching states 0..7 from ``x``, mid-step Park angle."""
    u_ab = np.array(state_voltages(u_dc))
    ang = float(motor.p) * (x[THETA] + 0.5 * dt * x[OMEGA])
    u_dq = u_ab @ rotation(ang).T
    return taylor_step(np.tile(x, (8, 1)), u_dq, motor, dt)


def candidate_costs(  # noqa: PLR0917
    x: Array,
    refs: tuple[float, float, float],
    weights: tuple[float, float, float, float],
    motor: MotorModel,
    dt: float,
    u_dc: float,
) -> tuple[Array, Array]:
    """Cost (17) without the limit term, and ``|i|^2``, for states 0..7 (two 8-vectors)."""
    theta_ref, omega_ref, alpha_ref = refs
    w1, w2, w3, w4 = weights
    xp = candidate_predictions(x, motor, dt, u_dc)
    i_ref = (x[T_LOAD] + motor.b_visc * x[OMEGA] + motor.j_rotor * alpha_ref) / motor.k_t
    cost = (
        w1 * (theta_ref - xp[:, THETA]) ** 2
        + w2 * (omega_ref - xp[:, OMEGA]) ** 2
        + w3 * (i_ref - xp[:, I_Q]) ** 2
        + w4 * xp[:, I_D] ** 2
    )
    return cost, xp[:, I_D] ** 2 + xp[:, I_Q] ** 2


def select_vector(cost: Array, i2: Array, i_max: float, prev_vector: int) -> tuple[int, float]:
    """Argmin over states 0..6 with the limit (21) as +inf, fallback smallest ``|i|``,
    then 000/111 by fewest commutations from ``prev_vector``."""
    g = np.where(i2[:7] > i_max * i_max, np.inf, cost[:7])
    if np.isinf(g).all():
        best, best_cost = int(np.argmin(i2[:7])), math.inf
    else:
        best = int(np.argmin(g))
        best_cost = float(g[best])
    if best == 0:
        best = 7 if bin(prev_vector).count("1") >= 2 else 0
    return best, best_cost


class ReferenceMpcFirmware:
    """The MPC firmware (both variants, both delays) on numpy arrays.

    Same interface and timing as :class:`firmware_model.firmware.MpcFirmware`.
    """

    def __init__(self, cfg: FirmwareConfig) -> None:
        if cfg.kind is ControllerKind.FOC or cfg.weights is None:
            raise ValueError("ReferenceMpcFirmware needs an MPC config with weights")
        self.cfg = cfg
        w = cfg.weights
        self._position = cfg.kind is ControllerKind.MPC_POSITION
        self._weights = (w.w1 if self._position else 0.0, w.w2, w.w3, w.w4)
        t = cfg.ekf
        self._Q = np.diag([t.q_i, t.q_i, t.q_omega, t.q_theta, t.q_t_load])
        self._R = np.diag([t.r_i, t.r_i, t.r_theta])
        self._u_ab = np.array(state_voltages(cfg.u_dc))
        self._ramp = RampGenerator(cfg.moves, theta0=cfg.encoder_offset)
        self._encoder = EncoderUnwrapper(cfg.sensors.encoder_counts)
        self.reset()

    @property
    def config(self) -> FirmwareConfig:
        """The configuration it was built from."""
        return self.cfg

    def reset(self) -> None:
        """Back to the state before the first step."""
        t = self.cfg.ekf
        self._k = 0
        self._encoder.reset()
        self._vector = 0
        self.x = np.zeros(5)
        self.P = np.diag([10 * t.r_i, 10 * t.r_i, 1.0, 10 * t.r_theta, 0.1])
        self.x_c = self.x.copy()
        self.P_c = self.P.copy()
        self.cost = math.nan

    @property
    def log(self) -> FirmwareLog:
        """References and corrected estimates at ``t_k`` of the last step."""
        k = max(self._k - 1, 0)
        theta_ref, omega_ref, alpha_ref = self._ramp.reference(k * self.cfg.t_s)
        return FirmwareLog(
            theta_ref=theta_ref - self.cfg.encoder_offset,
            omega_ref=omega_ref,
            alpha_ref=alpha_ref,
            theta_hat=float(self.x_c[THETA]) - self.cfg.encoder_offset,
            omega_hat=float(self.x_c[OMEGA]),
            t_load_hat=float(self.x_c[T_LOAD]),
            i_d_hat=float(self.x_c[I_D]),
            i_q_hat=float(self.x_c[I_Q]),
            cost=self.cost,
        )

    def step(self, meas: Measurement) -> GateCommand:
        """Handle the measurement at ``t_k``; return the vector."""
        cfg, motor, dt = self.cfg, self.cfg.motor, self.cfg.t_s
        i_ab = np.array(currents_alpha_beta(meas.i_a_code, meas.i_b_code, cfg.sensors.adc_lsb))
        theta_m = ((self._encoder.update(meas.encoder_count) + 0.5)
                   * self._encoder.radians_per_count + self.cfg.encoder_offset)
        i_dq = rotation(motor.p * theta_m) @ i_ab
        y = np.array([i_dq[0], i_dq[1], theta_m])
        if self._k == 0:
            self.x = np.array([y[0], y[1], 0.0, theta_m, 0.0])
        x_c, P_c = ekf_correct(self.x, self.P, y, self._R)
        prev = self._vector
        if cfg.actuation_delay_steps == 0:
            base, t_b = x_c, self._k * dt
        else:
            base, self.P = ekf_predict(x_c, P_c, self._u_ab[prev], self._Q, motor, dt)
            t_b = (self._k + 1) * dt
        theta_ref, omega_ref, alpha_ref = self._ramp.reference(t_b + dt)
        if not self._position:
            omega_ref = omega_ref + cfg.position_kp * (self._ramp.reference(t_b)[0] - base[THETA])
        cost, i2 = candidate_costs(
            base, (theta_ref, omega_ref, alpha_ref), self._weights, motor, dt, cfg.u_dc
        )
        vector, best_cost = select_vector(cost, i2, cfg.i_max, prev)
        if cfg.actuation_delay_steps == 0:
            self.x, self.P = ekf_predict(x_c, P_c, self._u_ab[vector], self._Q, motor, dt)
        else:
            self.x = base
        self.x_c, self.P_c = x_c, P_c
        self._vector, self.cost = vector, best_cost
        self._k += 1
        return GateCommand(counter=meas.counter, vector=vector)
