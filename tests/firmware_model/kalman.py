"""Test helper: the EKF kernels of :mod:`firmware_model.ekf` wrapped with state."""

from __future__ import annotations

from typing import TYPE_CHECKING

from firmware_model.ekf import (
    Cov,
    Noise,
    correct,
    initial_covariance,
    predict_with_jacobian,
    propagate_covariance,
)
from firmware_model.predictor import ModelParams, State, model_params

if TYPE_CHECKING:
    from firmware_model.config import EkfTuning, MotorModel


class KalmanFilter:
    """EKF with state, over x = [i_d, i_q, omega, theta, t_load].

    ============  ==========================================================
    attribute     meaning
    ============  ==========================================================
    ``x``         current estimate (A, A, rad/s, rad, N*m), see ``stage``
    ``P``         its covariance, packed upper triangle (:data:`Cov`)
    ``stage``     ``"predicted"`` or ``"corrected"``
    ============  ==========================================================

    Parameters
    ----------
    motor : MotorModel
        The firmware's motor model.
    dt : float
        Step of the filter, s.
    tuning : EkfTuning
        Noise variances.
    x0 : State, optional
        Initial (predicted) state; zero by default.
    """

    __slots__ = ("P", "_mp", "_q", "_r", "_tuning", "_x0", "x")

    def __init__(
        self, motor: MotorModel, dt: float, tuning: EkfTuning, x0: State | None = None
    ) -> None:
        self._mp = model_params(motor, dt)
        self._tuning = tuning
        self._q: Noise = (tuning.q_i, tuning.q_omega, tuning.q_theta, tuning.q_t_load)
        self._r = (tuning.r_i, tuning.r_theta)
        self._x0: State = x0 if x0 is not None else (0.0, 0.0, 0.0, 0.0, 0.0)
        self.x: State = self._x0
        self.P: Cov = initial_covariance(tuning)

    @property
    def params(self) -> ModelParams:
        """The kernels' model parameter tuple."""
        return self._mp

    @property
    def noise(self) -> Noise:
        """Process-noise variances per step."""
        return self._q

    def reset(self, x0: State | None = None) -> None:
        """Back to the initial state and covariance."""
        self.x = x0 if x0 is not None else self._x0
        self.P = initial_covariance(self._tuning)

    def correct(self, y_id: float, y_iq: float, y_theta: float) -> None:
        """Measurement update with measured ``i_d, i_q`` (A) and ``theta`` (rad)."""
        self.x, self.P = correct(self.x, self.P, (y_id, y_iq, y_theta), self._r)

    def predict(self, u_alpha: float, u_beta: float) -> None:
        """Time update over one step with ``u_alpha_beta`` (V) applied."""
        x_next, F = predict_with_jacobian(self.x, u_alpha, u_beta, self._mp)
        self.P = propagate_covariance(self.P, F, self._q)
        self.x = x_next
