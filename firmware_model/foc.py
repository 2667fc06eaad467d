"""Cascade FOC baseline: P position -> PI speed -> PI currents -> centre-aligned SVPWM.

Once per PWM period ``T = 1/pwm_frequency`` (docs/design/spec.md §1, "with the common
compensations"):

1. Position P (``position_kp``, 1/s) with speed feed-forward:
   ``omega_cmd = omega_ref + K_p,pos (theta_ref - theta_hat)``.
2. Speed PI (``speed_kp`` A*s/rad, ``speed_ki`` A/rad) with acceleration, friction and
   load-torque feed-forward ``(J alpha_ref + B omega_ref + T_l_hat)/k_t``; output
   limited to ``+-i_max``, conditional-integration anti-windup.
3. Current PIs (``current_kp`` V/A, ``current_ki`` V/(A*s)) on ``i_d* = 0`` and
   ``i_q*`` with decoupling (``-p w L_q i_q`` on d), back-EMF (``+p w (L_d i_d +
   psi_p)`` on q) and resistive-drop (``+R i_q*`` on q) feed-forward; the dq voltage
   is limited to ``u_dc / sqrt(3)`` (SVPWM linear range), again with conditional
   integration.
4. Inverse Park at the electrical angle of the middle of the period the duties act
   over, then :mod:`firmware_model.svpwm`.

Speed and load torque come from the **same EKF** as the MPC's (:mod:`firmware_model.ekf`),
run at the PWM period and fed with the mean alpha-beta voltage of the duties it applied
(centre-aligned PWM sampled in the middle of the zero vector sees the mean current, so
the averaged model is the right one). Why not a PLL: the EKF uses the measured currents
as a torque feed-forward, so its speed estimate has no lag during the 4500 rad/s^2
ramps, the FOC and MPC see the speed through the same filter (a fair comparison), and
its load estimate rejects a load step (or the torque a wrong J leaves short during a
ramp) at the observer's pace instead of the speed PI integral's (a 7.6 A step needs
7.6 A / K_i = 5.2 mrad of integrated speed error with the paper motor's 1458 A/rad).
The log's ``t_load_hat`` stays NaN, as docs/design/spec.md §5 wants for FOC
(:attr:`FocFirmware.state_estimate` has the estimate).

Why the two feed-forwards beyond the classic decoupling and back-EMF (measured with
``scripts/figures.py``, README "Any motor"):

* **Resistive drop** ``R i_q*``: the technical optimum's PI cancels the winding pole, so
  its integral alone must supply ``R i``. At a current step the voltage limit holds
  the integral (conditional integration) while the current rises, and afterwards the
  current creeps to its reference with the winding's time constant ``L/R`` (2.75 ms on
  the paper motor: i_q 38.5 -> 39.9 A over 7 ms against i_q* = 40 A at the ramp's
  start). With the drop fed forward the integral only takes up the model's error.
* **Load estimate** ``T_l_hat / k_t``: see above; with the plant's J +20 % and R +30 %
  against the firmware's belief and a 2 deg encoder offset, the position error grows
  1.8x instead of 2.3x.

With ``actuation_delay_steps = 1`` the controller runs on the EKF's prediction at
``t_{k+1}`` (made with the duties already applied), the usual delay compensation.

Examples
--------
>>> from firmware_model.config import ControllerKind, FirmwareConfig, MotorModel
>>> from firmware_model.signals import Measurement
>>> m = MotorModel(r_s=0.12, l_d=3.3e-4, l_q=3.3e-4, psi_p=0.07 / 7.5, p=5,
...                j_rotor=5.88e-4, b_visc=1e-4)
>>> fw = FocFirmware(FirmwareConfig(kind=ControllerKind.FOC, motor=m))
>>> cmd = fw.step(Measurement(counter=3, i_a_code=0, i_b_code=0, encoder_count=0))
>>> cmd.counter, all(abs(c - 2048) < 16 for c in (cmd.duty_a_code, cmd.duty_b_code,
...                                                   cmd.duty_c_code))
(3, True)
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from firmware_model import ekf as _ekf
from firmware_model import workspace as _w
from firmware_model.clock import busy_wait
from firmware_model.config import ControllerKind, FirmwareConfig
from firmware_model.jit import JIT, float_buffer, int_buffer, kernel
from firmware_model.ramp import RampGenerator
from firmware_model.signals import PwmCommand
from firmware_model.stimulus import stimulus_at
from firmware_model.svpwm import limit_voltage, mean_voltage, modulate

if TYPE_CHECKING:

    from firmware_model.jit import FloatBuffer, IntBuffer
    from firmware_model.predictor import State
    from firmware_model.signals import Measurement

_SQRT3 = math.sqrt(3.0)

# FOC-specific float fields (after the common header of firmware_model.workspace)
_POS_KP = _w.COMMON_END  # position P, 1/s
_SPEED_KP = _POS_KP + 1  # speed PI, A*s/rad
_SPEED_KI = _POS_KP + 2  # A/rad
_CUR_KP = _POS_KP + 3  # current PI, V/A
_CUR_KI = _POS_KP + 4  # V/(A*s)
_UAB = _POS_KP + 5  # mean alpha-beta voltage of the duties applied last (2 floats)
_INT_W = _POS_KP + 7  # speed integrator, A
_INT_D = _POS_KP + 8  # current integrators, V
_INT_Q = _POS_KP + 9
assert _INT_Q < _w.SEG


@kernel
def foc_step(ws: FloatBuffer, iw: IntBuffer, i_a_code: int, i_b_code: int,  # noqa: PLR0917
             encoder_count: int, periods: int) -> tuple[int, int, int]:
    """One step of the FOC firmware on its workspace; returns the duty codes.

    The body of :meth:`FocFirmware.step` (compiled as one function when numba is on).
    ``periods`` = PWM periods since the previous measurement (its counter gap; 1 when
    none was lost): time base and estimate advance by that many, the lost ones with the
    duties the power stage held.
    """
    k = iw[_w.K]
    mp = _w.model_tuple(ws)
    dt = mp[8]
    y = _w.measured_outputs(ws, iw, i_a_code, i_b_code, encoder_count)
    q = (ws[_w.Q], ws[_w.Q + 1], ws[_w.Q + 2], ws[_w.Q + 3])
    P = _w.read_cov(ws, _w.P)
    delay = iw[_w.DELAY]
    u_prev_a, u_prev_b = ws[_UAB], ws[_UAB + 1]  # mean voltage of the duties applied last
    # what acts over a period no fresh command reached: the last duties, or none (50 %)
    holds = iw[_w.MISSED_HOLDS] != 0
    u_miss_a = u_prev_a if holds else 0.0
    u_miss_b = u_prev_b if holds else 0.0
    if iw[_w.INIT] != 0:  # first step (or first after a restart): start from y
        x: State = (y[0], y[1], 0.0, y[2], 0.0)
        iw[_w.INIT] = 0
        if periods > 1:  # a gap right before a restart: nothing to bridge, the time base
            k += periods - 1  # still advances by it
            iw[_w.GAPS] += 1
            iw[_w.GAP_PERIODS] += periods - 1
    else:
        x = _w.read_state(ws, _w.X)
        if periods > 1:  # lost measurements: bridge them with what the stage applied
            # delay 0: the lost steps' periods had no fresh command; delay 1: the first
            # one still had the last duties (computed before the loss), the rest none
            if delay != 0:
                x, P = _ekf.bridge(x, P, u_prev_a, u_prev_b, mp, q, 1)
                x, P = _ekf.bridge(x, P, u_miss_a, u_miss_b, mp, q, periods - 2)
                u_prev_a, u_prev_b = u_miss_a, u_miss_b  # the period after the gap too
            else:
                x, P = _ekf.bridge(x, P, u_miss_a, u_miss_b, mp, q, periods - 1)
            k += periods - 1
            iw[_w.GAPS] += 1
            iw[_w.GAP_PERIODS] += periods - 1
    x_c, P_c = _ekf.correct(x, P, y, (ws[_w.R], ws[_w.R + 1]))
    if delay == 0:
        base = x_c
        t_b = k * dt
    else:
        base, F = _ekf.predict_with_jacobian(x_c, u_prev_a, u_prev_b, mp)
        _w.write_cov(ws, _w.P, _ekf.propagate_covariance(P_c, F, q))
        t_b = (k + 1) * dt
    i_d, i_q, w, th, t_load = base
    r, l_d, l_q, psi, p, j, b, k_t, _dt = mp
    theta_ref, omega_ref, alpha_ref = _w.reference_at(ws, iw, t_b)
    q = (q[0], q[1], q[2], _w.load_variance(ws, iw[_w.NSEG], t_b, dt))
    # position P with speed feed-forward
    omega_cmd = omega_ref + ws[_POS_KP] * (theta_ref - th)
    # speed PI with acceleration, friction and load-torque feed-forward, limit +-i_max
    e_w = omega_cmd - w
    i_ff = (j * alpha_ref + b * omega_ref + t_load) / k_t
    int_w_old = ws[_INT_W]
    int_w = int_w_old + ws[_SPEED_KI] * dt * e_w
    i_q_ref = i_ff + ws[_SPEED_KP] * e_w + int_w
    i_max = ws[_w.I_MAX]
    if i_q_ref > i_max:
        i_q_ref = i_max
        if e_w > 0.0:
            int_w = int_w_old
    elif i_q_ref < -i_max:
        i_q_ref = -i_max
        if e_w < 0.0:
            int_w = int_w_old
    n_stim = iw[_w.STIM_N]
    d_uq = 0.0
    if n_stim > 0:  # a frequency-response stimulus at the current reference / the output
        d = stimulus_at(ws, iw[_w.STIM_OFF], n_stim, t_b)
        d_uq = d[3]
        i_q_ref = min(max(i_q_ref + d[2], -i_max), i_max)
    # current PIs with decoupling, back-EMF and resistive-drop feed-forward
    e_d = -i_d
    e_q = i_q_ref - i_q
    w_el = p * w
    int_d = ws[_INT_D] + ws[_CUR_KI] * dt * e_d
    int_q = ws[_INT_Q] + ws[_CUR_KI] * dt * e_q
    u_d = ws[_CUR_KP] * e_d + int_d - w_el * l_q * i_q
    u_q = ws[_CUR_KP] * e_q + int_q + w_el * (l_d * i_d + psi) + r * i_q_ref
    u_q += d_uq
    u_dc = ws[_w.U_DC]
    u_d, u_q_out, limited = limit_voltage(u_d, u_q, u_dc / _SQRT3)
    if limited:
        int_d = ws[_INT_D]
        int_q = ws[_INT_Q]
    # inverse Park at mid-period of the interval the duties act over
    ang_u = p * (th + 0.5 * dt * w)
    c_u = math.cos(ang_u)
    s_u = math.sin(ang_u)
    codes = modulate(u_d * c_u - u_q_out * s_u, u_d * s_u + u_q_out * c_u, u_dc)
    u_ab = mean_voltage(codes, u_dc)
    if delay == 0:
        x_p, F = _ekf.predict_with_jacobian(x_c, u_ab[0], u_ab[1], mp)
        _w.write_state(ws, _w.X, x_p)
        _w.write_cov(ws, _w.P, _ekf.propagate_covariance(P_c, F, q))
    else:
        _w.write_state(ws, _w.X, base)
    ws[_INT_W] = int_w
    ws[_INT_D] = int_d
    ws[_INT_Q] = int_q
    _w.write_state(ws, _w.XC, x_c)
    _w.write_cov(ws, _w.PC, P_c)
    iw[_w.CODES] = codes[0]
    iw[_w.CODES + 1] = codes[1]
    iw[_w.CODES + 2] = codes[2]
    ws[_UAB] = u_ab[0]
    ws[_UAB + 1] = u_ab[1]
    iw[_w.K] = k + 1
    _w.store_log(ws, iw, k * dt, True)
    if n_stim > 0:  # the probed total signal at the injection point (cost is NaN in FOC)
        probe = iw[_w.STIM_PROBE]
        ws[_w.LOG + 8] = (u_q if probe == _w.PROBE_U_Q
                          else i_q_ref if probe == _w.PROBE_I_Q_REF else math.nan)
    return codes


class FocFirmware(_w.WorkspaceFirmware):
    """Cascade FOC with SVPWM, one step per PWM period.

    The step runs as one kernel, :func:`foc_step`, over the flat workspace of
    :mod:`firmware_model.workspace` (compiled when numba is available).

    Parameters
    ----------
    cfg : FirmwareConfig
        ``kind`` must be ``FOC``; gains in ``cfg.foc``, limit ``cfg.i_max``.

    Raises
    ------
    ValueError
        For a non-FOC config.
    """

    __slots__ = ("_cfg", "_extra", "_iw", "_ws")
    _PWM = True

    def __init__(self, cfg: FirmwareConfig) -> None:
        if cfg.kind is not ControllerKind.FOC:
            raise ValueError("FocFirmware needs a FOC config")
        self._cfg = cfg
        self._extra = cfg.extra_compute_delay
        dt = cfg.control_period
        segments = RampGenerator(cfg.moves, theta0=cfg.encoder_offset).segments
        values = [0.0] * (_w.SEG + 4 * _w.MAX_SEGMENTS)
        ints = [0] * _w.INT_SIZE
        # q_* are per MPC step t_s. The filter's gains depend on q / (r dt^2) (the ratio of
        # the process- to the measurement-noise densities, q / dt over r dt), and r is per
        # sample: (dt / t_s)^2 keeps the observer's dynamics, in seconds, those of t_s.
        _w.estimator_values(values, ints, cfg, dt, (dt / cfg.t_s) ** 2)
        g = cfg.foc
        values[_POS_KP:_POS_KP + 5] = (g.position_kp, g.speed_kp, g.speed_ki, g.current_kp,
                                       g.current_ki)
        _w.add_stimuli(values, ints, cfg.stimuli)
        self._ws = float_buffer(values)
        self._iw = int_buffer(ints)
        _w.write_profile(self._ws, self._iw, segments)
        if JIT:  # compile (or load) the step now, not at the first measurement
            foc_step(float_buffer(self._ws), int_buffer(self._iw), 0, 0, 0, 1)
        self.reset()

    def _restart_outputs(self) -> None:
        """50 % duties (zero voltage), integrators zero."""
        ws, iw = self._ws, self._iw
        codes = modulate(0.0, 0.0, self._cfg.u_dc)
        for i in range(3):
            iw[_w.CODES + i] = codes[i]
        ws[_UAB] = 0.0
        ws[_UAB + 1] = 0.0
        ws[_INT_W] = 0.0
        ws[_INT_D] = 0.0
        ws[_INT_Q] = 0.0

    def idle(self, meas: Measurement, periods: int = 1) -> PwmCommand:
        """A disabled step: no control, 50 % duties (zero voltage) with ``enable`` = 0 (the
        power stage is not to be driven: the plant applies its safe state), encoder
        followed."""
        _w.idle_step(self._ws, self._iw, meas.i_a_code, meas.i_b_code, meas.encoder_count,
                     periods)
        codes = modulate(0.0, 0.0, self._cfg.u_dc)
        for i in range(3):
            self._iw[_w.CODES + i] = codes[i]
        self._ws[_UAB] = 0.0
        self._ws[_UAB + 1] = 0.0
        return PwmCommand(meas.counter, codes[0], codes[1], codes[2], False)

    def step(self, meas: Measurement, periods: int = 1) -> PwmCommand:
        """Handle the measurement (zero-vector centre) sampled ``periods`` PWM periods after
        the previous one (1 = none lost); return duty codes."""
        a, b, c = foc_step(self._ws, self._iw, meas.i_a_code, meas.i_b_code,
                           meas.encoder_count, periods)
        if self._extra > 0.0:
            busy_wait(self._extra)
        return PwmCommand(meas.counter, a, b, c)  # positional: ~0.15 µs less per step
