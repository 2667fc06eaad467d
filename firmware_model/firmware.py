"""The firmware: measurement in, command out, once per control period.

:func:`build_firmware` returns a :class:`Firmware` for the configured controller:

* :class:`MpcFirmware` (``mpc_position`` and ``mpc_speed_p``): EKF + FCS-MPC,
  answering each measurement with a :class:`~firmware_model.signals.GateCommand`.
* :class:`~firmware_model.foc.FocFirmware` (``foc``): cascade FOC + SVPWM,
  answering with a :class:`~firmware_model.signals.PwmCommand`.

Timing (SPEC §3, the plant follows it exactly). The ``k``-th call of ``step``
handles the measurement sampled at ``t_k = k * control_period``.

* ``actuation_delay_steps = 0``: the returned command acts over
  ``[t_k, t_{k+1}]``; the candidates are optimised over that interval against the
  references at ``t_{k+1}``.
* ``actuation_delay_steps = 1``: the command acts over ``[t_{k+1}, t_{k+2}]``. The
  firmware first predicts ``x(t_{k+1})`` from the corrected estimate with the
  command it returned at step ``k-1`` (vector 0 / 50 % duties before the first),
  then optimises over ``[t_{k+1}, t_{k+2}]`` against the references at ``t_{k+2}``.

In both cases the EKF is propagated with the command that actually acts over each
interval, so its prediction for the next measurement is consistent.

Everything is deterministic; the only clock use is the optional busy-wait of
``extra_compute_delay`` (:func:`firmware_model.clock.busy_wait`).

Example
-------
>>> from firmware_model.config import ControllerKind, FirmwareConfig, MotorModel
>>> from firmware_model.ramp import paper_moves
>>> from firmware_model.signals import Measurement
>>> from firmware_model.weights import WeightReading, paper_weights
>>> m = MotorModel(r_s=0.12, l_d=3.3e-4, l_q=3.3e-4, psi_p=0.07 / 7.5, p=5,
...                j_rotor=5.88e-4, b_visc=1e-4)
>>> cfg = FirmwareConfig(kind=ControllerKind.MPC_POSITION, motor=m, moves=paper_moves(),
...                      weights=paper_weights(WeightReading.ELECTRICAL, 5))
>>> fw = build_firmware(cfg)
>>> cmd = fw.step(Measurement(counter=7, i_a_code=0, i_b_code=0, encoder_count=0))
>>> cmd.counter, 0 <= cmd.vector <= 7
(7, True)
"""

from __future__ import annotations

import math
from typing import Protocol

from firmware_model import ekf as _ekf
from firmware_model import mpc as _mpc
from firmware_model.clock import busy_wait
from firmware_model.config import ControllerKind, FirmwareConfig
from firmware_model.foc import FocFirmware
from firmware_model.predictor import State, model_params
from firmware_model.ramp import RampGenerator
from firmware_model.sensors import EncoderUnwrapper
from firmware_model.signals import Command, FirmwareLog, GateCommand, Measurement
from firmware_model.transforms import state_voltages

_SQRT3 = math.sqrt(3.0)


class Firmware(Protocol):
    """What every firmware variant offers the bench."""

    @property
    def config(self) -> FirmwareConfig:
        """The configuration it was built from."""
        ...

    @property
    def log(self) -> FirmwareLog:
        """References at ``t_k`` and corrected estimates at ``t_k`` of the last step."""
        ...

    def step(self, meas: Measurement) -> Command:
        """Handle the measurement sampled at ``t_k``; return the command (counter echoed)."""
        ...

    def reset(self) -> None:
        """Back to the state before the first step (``k = 0``)."""
        ...


class MpcFirmware:
    """EKF + FCS-MPC firmware (paper Fig. 1 position, Fig. 2 P+speed).

    Per step: decode the codes, EKF correction with ``y = [i_d, i_q, theta]``,
    (delay 1: predict to ``t_{k+1}`` with the applied vector), choose the vector by
    cost (17), EKF prediction with the vector that acts next.

    Parameters
    ----------
    cfg : FirmwareConfig
        ``kind`` must be ``MPC_POSITION`` or ``MPC_SPEED_P``; ``weights`` set.

    Raises
    ------
    ValueError
        For a FOC config.
    """

    __slots__ = (
        "_P",
        "_P_c",
        "_cfg",
        "_cost",
        "_delay",
        "_dt",
        "_encoder",
        "_extra",
        "_i_max",
        "_k",
        "_kp",
        "_lsb",
        "_mp",
        "_position",
        "_q",
        "_r",
        "_rad_per_count",
        "_ramp",
        "_u_ab",
        "_u_dc",
        "_vector",
        "_w_speed",
        "_weights",
        "_x",
        "_x_c",
    )

    def __init__(self, cfg: FirmwareConfig) -> None:
        if cfg.kind is ControllerKind.FOC or cfg.weights is None:
            raise ValueError("MpcFirmware needs an MPC config with weights")
        self._cfg = cfg
        self._position = cfg.kind is ControllerKind.MPC_POSITION
        self._dt = cfg.t_s
        self._mp = model_params(cfg.motor, cfg.t_s)
        w = cfg.weights
        self._weights = (w.w1, w.w2, w.w3, w.w4)
        self._w_speed = (w.w2, w.w3, w.w4)
        self._i_max = cfg.i_max
        self._u_dc = cfg.u_dc
        self._u_ab = state_voltages(cfg.u_dc)
        self._kp = cfg.position_kp
        self._delay = cfg.actuation_delay_steps
        self._extra = cfg.extra_compute_delay
        self._lsb = cfg.sensors.adc_lsb
        self._encoder = EncoderUnwrapper(cfg.sensors.encoder_counts)
        self._rad_per_count = self._encoder.radians_per_count
        self._ramp = RampGenerator(cfg.moves)
        t = cfg.ekf
        self._q = (t.q_i, t.q_omega, t.q_theta, t.q_t_load)
        self._r = (t.r_i, t.r_theta)
        self.reset()

    @property
    def config(self) -> FirmwareConfig:
        """The configuration it was built from."""
        return self._cfg

    def reset(self) -> None:
        """Back to the state before the first step."""
        self._k = 0
        self._encoder.reset()
        self._vector = 0
        self._x: State = (0.0, 0.0, 0.0, 0.0, 0.0)
        self._P: _ekf.Cov = _ekf.initial_covariance(self._cfg.ekf)
        self._x_c: State = self._x
        self._P_c: _ekf.Cov = self._P
        self._cost = math.nan

    @property
    def steps(self) -> int:
        """Number of steps handled since the last reset."""
        return self._k

    @property
    def state_estimate(self) -> tuple[State, _ekf.Cov]:
        """Corrected estimate at ``t_k`` of the last step and its covariance."""
        return self._x_c, self._P_c

    @property
    def log(self) -> FirmwareLog:
        """References at ``t_k``, corrected estimates at ``t_k``, winning cost."""
        k = self._k - 1 if self._k > 0 else 0
        theta_ref, omega_ref, alpha_ref = self._ramp.reference(k * self._dt)
        i_d, i_q, w, th, tl = self._x_c
        return FirmwareLog(
            theta_ref=theta_ref,
            omega_ref=omega_ref,
            alpha_ref=alpha_ref,
            theta_hat=th,
            omega_hat=w,
            t_load_hat=tl,
            i_d_hat=i_d,
            i_q_hat=i_q,
            cost=self._cost,
        )

    def step(self, meas: Measurement) -> GateCommand:
        """Handle the measurement sampled at ``t_k``; return the vector (counter echoed)."""
        k = self._k
        dt = self._dt
        mp = self._mp
        # --- sensors: dq currents with the measured angle, multi-turn angle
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
        # --- EKF correction at t_k
        x_c, P_c = _ekf.correct(self._x, self._P, y, self._r)
        prev = self._vector
        u_ab = self._u_ab
        if self._delay == 0:
            base = x_c
            t_b = k * dt
        else:
            u_a, u_b = u_ab[prev]
            base, F = _ekf.predict_with_jacobian(x_c, u_a, u_b, mp)
            self._P = _ekf.propagate_covariance(P_c, F, self._q)
            t_b = (k + 1) * dt
        # --- FCS-MPC over [t_b, t_b + T] against references at t_b + T
        ramp = self._ramp
        theta_ref, omega_ref, alpha_ref = ramp.reference(t_b + dt)
        if self._position:
            vector, cost = _mpc.select_position(
                base,
                (theta_ref, omega_ref, alpha_ref),
                prev,
                mp,
                self._weights,
                self._i_max,
                self._u_dc,
            )
        else:
            theta_b = ramp.reference(t_b)[0]
            omega_cmd = omega_ref + self._kp * (theta_b - base[3])
            vector, cost = _mpc.select_speed(
                base, (omega_cmd, alpha_ref), prev, mp, self._w_speed, self._i_max, self._u_dc
            )
        if self._delay == 0:
            u_a, u_b = u_ab[vector]
            self._x, F = _ekf.predict_with_jacobian(x_c, u_a, u_b, mp)
            self._P = _ekf.propagate_covariance(P_c, F, self._q)
        else:
            self._x = base
        self._x_c = x_c
        self._P_c = P_c
        self._vector = vector
        self._cost = cost
        self._k = k + 1
        if self._extra > 0.0:
            busy_wait(self._extra)
        return GateCommand(counter=meas.counter, vector=vector)


def build_firmware(cfg: FirmwareConfig) -> Firmware:
    """The firmware for ``cfg.kind``: :class:`MpcFirmware` or ``FocFirmware``."""
    if cfg.kind is ControllerKind.FOC:
        return FocFirmware(cfg)
    return MpcFirmware(cfg)
