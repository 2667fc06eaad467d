"""Cascade FOC baseline: P position -> PI speed -> PI currents -> centre-aligned SVPWM.

Once per PWM period ``T = 1/pwm_frequency`` (SPEC §1, "with the common
compensations"):

1. Position P (``position_kp``, 1/s) with speed feed-forward:
   ``omega_cmd = omega_ref + K_p,pos (theta_ref - theta_hat)``.
2. Speed PI (``speed_kp`` A*s/rad, ``speed_ki`` A/rad) with acceleration and
   friction feed-forward ``(J alpha_ref + B omega_ref)/k_t``; output limited to
   ``+-i_max``, conditional-integration anti-windup.
3. Current PIs (``current_kp`` V/A, ``current_ki`` V/(A*s)) on ``i_d* = 0`` and
   ``i_q*`` with decoupling (``-p w L_q i_q`` on d) and back-EMF feed-forward
   (``+p w (L_d i_d + psi_p)`` on q); the dq voltage is limited to
   ``u_dc / sqrt(3)`` (SVPWM linear range), again with conditional integration.
4. Inverse Park at the electrical angle of the middle of the period the duties act
   over, then :mod:`firmware_model.svpwm`.

Speed comes from the **same EKF** as the MPC (:mod:`firmware_model.ekf`), run at the
PWM period and fed with the mean alpha-beta voltage of the duties it applied
(centre-aligned PWM sampled in the middle of the zero vector sees the mean
current, so the averaged model is the right one). Why not a PLL: the EKF uses the
measured currents as a torque feed-forward, so its speed estimate has no lag during
the 4500 rad/s^2 ramps, the FOC and MPC see the speed through the same filter
(a fair comparison), and its load estimate is there for diagnostics
(:attr:`FocFirmware.state_estimate`; the log's ``t_load_hat`` is NaN as SPEC §5
wants for FOC).

With ``actuation_delay_steps = 1`` the controller runs on the EKF's prediction at
``t_{k+1}`` (made with the duties already applied), the usual delay compensation.

Example
-------
>>> from firmware_model.config import ControllerKind, FirmwareConfig, MotorModel
>>> from firmware_model.signals import Measurement
>>> m = MotorModel(r_s=0.12, l_d=3.3e-4, l_q=3.3e-4, psi_p=0.07 / 7.5, p=5,
...                j_rotor=5.88e-4, b_visc=1e-4)
>>> fw = FocFirmware(FirmwareConfig(kind=ControllerKind.FOC, motor=m))
>>> cmd = fw.step(Measurement(counter=3, i_a_code=0, i_b_code=0, encoder_count=0))
>>> cmd.counter, cmd.duty_a_code, cmd.duty_b_code, cmd.duty_c_code
(3, 2048, 2048, 2048)
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from firmware_model import ekf as _ekf
from firmware_model.clock import busy_wait
from firmware_model.config import ControllerKind, FirmwareConfig
from firmware_model.predictor import State, model_params
from firmware_model.ramp import RampGenerator
from firmware_model.sensors import EncoderUnwrapper
from firmware_model.signals import FirmwareLog, PwmCommand
from firmware_model.svpwm import limit_voltage, mean_voltage, modulate

if TYPE_CHECKING:
    from firmware_model.signals import Measurement

_SQRT3 = math.sqrt(3.0)


class FocFirmware:
    """Cascade FOC with SVPWM, one step per PWM period.

    Parameters
    ----------
    cfg : FirmwareConfig
        ``kind`` must be ``FOC``; gains in ``cfg.foc``, limit ``cfg.i_max``.

    Raises
    ------
    ValueError
        For a non-FOC config.
    """

    __slots__ = (
        "_P",
        "_P_c",
        "_cfg",
        "_codes",
        "_delay",
        "_dt",
        "_encoder",
        "_extra",
        "_int_d",
        "_int_q",
        "_int_w",
        "_k",
        "_lsb",
        "_mp",
        "_q",
        "_r",
        "_rad_per_count",
        "_ramp",
        "_u_ab",
        "_x",
        "_x_c",
    )

    def __init__(self, cfg: FirmwareConfig) -> None:
        if cfg.kind is not ControllerKind.FOC:
            raise ValueError("FocFirmware needs a FOC config")
        self._cfg = cfg
        self._dt = cfg.control_period
        self._mp = model_params(cfg.motor, self._dt)
        self._delay = cfg.actuation_delay_steps
        self._extra = cfg.extra_compute_delay
        self._lsb = cfg.sensors.adc_lsb
        self._encoder = EncoderUnwrapper(cfg.sensors.encoder_counts)
        self._rad_per_count = self._encoder.radians_per_count
        self._ramp = RampGenerator(cfg.moves)
        t = cfg.ekf
        scale = self._dt / cfg.t_s  # q_* are per MPC step t_s (random walk: var ~ time)
        self._q = (t.q_i * scale, t.q_omega * scale, t.q_theta * scale, t.q_t_load * scale)
        self._r = (t.r_i, t.r_theta)
        self.reset()

    @property
    def config(self) -> FirmwareConfig:
        """The configuration it was built from."""
        return self._cfg

    def reset(self) -> None:
        """Back to the state before the first step (integrators zero, duties 50 %)."""
        self._k = 0
        self._encoder.reset()
        self._codes = modulate(0.0, 0.0, self._cfg.u_dc)
        self._u_ab = (0.0, 0.0)
        self._int_w = 0.0
        self._int_d = 0.0
        self._int_q = 0.0
        self._x: State = (0.0, 0.0, 0.0, 0.0, 0.0)
        self._P: _ekf.Cov = _ekf.initial_covariance(self._cfg.ekf)
        self._x_c: State = self._x
        self._P_c: _ekf.Cov = self._P

    @property
    def state_estimate(self) -> tuple[State, _ekf.Cov]:
        """Corrected EKF estimate at ``t_k`` of the last step and its covariance."""
        return self._x_c, self._P_c

    @property
    def log(self) -> FirmwareLog:
        """References and corrected estimates at ``t_k``; cost NaN (no cost in FOC).

        ``t_load_hat`` is NaN (SPEC §5): FOC does not use a load estimate; the EKF's
        internal one is available through :attr:`state_estimate`.
        """
        k = self._k - 1 if self._k > 0 else 0
        theta_ref, omega_ref, alpha_ref = self._ramp.reference(k * self._dt)
        i_d, i_q, w, th, _tl = self._x_c
        return FirmwareLog(
            theta_ref=theta_ref,
            omega_ref=omega_ref,
            alpha_ref=alpha_ref,
            theta_hat=th,
            omega_hat=w,
            t_load_hat=math.nan,
            i_d_hat=i_d,
            i_q_hat=i_q,
            cost=math.nan,
        )

    def step(self, meas: Measurement) -> PwmCommand:
        """Handle the measurement at ``t_k`` (zero-vector centre); return duty codes."""
        cfg = self._cfg
        foc = cfg.foc
        k = self._k
        dt = self._dt
        mp = self._mp
        lsb = self._lsb
        i_a = meas.i_a_code * lsb
        i_beta = (i_a + 2.0 * meas.i_b_code * lsb) / _SQRT3
        theta_m = self._encoder.update(meas.encoder_count) * self._rad_per_count
        ang = mp[4] * theta_m
        c = math.cos(ang)
        s = math.sin(ang)
        y = (i_a * c + i_beta * s, -i_a * s + i_beta * c, theta_m)
        if k == 0:
            self._x = (y[0], y[1], 0.0, theta_m, 0.0)
        x_c, P_c = _ekf.correct(self._x, self._P, y, self._r)
        if self._delay == 0:
            base = x_c
            t_b = k * dt
        else:
            u_a, u_b = self._u_ab
            base, F = _ekf.predict_with_jacobian(x_c, u_a, u_b, mp)
            self._P = _ekf.propagate_covariance(P_c, F, self._q)
            t_b = (k + 1) * dt
        i_d, i_q, w, th, _tl = base
        _r, l_d, l_q, psi, p, j, b, k_t, _dt = mp
        theta_ref, omega_ref, alpha_ref = self._ramp.reference(t_b)
        # position P with speed feed-forward
        omega_cmd = omega_ref + foc.position_kp * (theta_ref - th)
        # speed PI with acceleration + friction feed-forward, limit +-i_max
        e_w = omega_cmd - w
        i_ff = (j * alpha_ref + b * omega_ref) / k_t
        int_w = self._int_w + foc.speed_ki * dt * e_w
        i_q_ref = i_ff + foc.speed_kp * e_w + int_w
        i_max = cfg.i_max
        if i_q_ref > i_max:
            i_q_ref = i_max
            if e_w > 0.0:
                int_w = self._int_w
        elif i_q_ref < -i_max:
            i_q_ref = -i_max
            if e_w < 0.0:
                int_w = self._int_w
        # current PIs with decoupling and back-EMF feed-forward
        e_d = -i_d
        e_q = i_q_ref - i_q
        w_el = p * w
        int_d = self._int_d + foc.current_ki * dt * e_d
        int_q = self._int_q + foc.current_ki * dt * e_q
        u_d = foc.current_kp * e_d + int_d - w_el * l_q * i_q
        u_q = foc.current_kp * e_q + int_q + w_el * (l_d * i_d + psi)
        u_d, u_q, limited = limit_voltage(u_d, u_q, cfg.u_dc / _SQRT3)
        if limited:
            int_d = self._int_d
            int_q = self._int_q
        # inverse Park at mid-period of the interval the duties act over
        ang_u = p * (th + 0.5 * dt * w)
        c_u = math.cos(ang_u)
        s_u = math.sin(ang_u)
        codes = modulate(u_d * c_u - u_q * s_u, u_d * s_u + u_q * c_u, cfg.u_dc)
        u_ab = mean_voltage(codes, cfg.u_dc)
        if self._delay == 0:
            x_p, F = _ekf.predict_with_jacobian(x_c, u_ab[0], u_ab[1], mp)
            self._x = x_p
            self._P = _ekf.propagate_covariance(P_c, F, self._q)
        else:
            self._x = base
        self._int_w = int_w
        self._int_d = int_d
        self._int_q = int_q
        self._x_c = x_c
        self._P_c = P_c
        self._codes = codes
        self._u_ab = u_ab
        self._k = k + 1
        if self._extra > 0.0:
            busy_wait(self._extra)
        return PwmCommand(
            counter=meas.counter, duty_a_code=codes[0], duty_b_code=codes[1], duty_c_code=codes[2]
        )
