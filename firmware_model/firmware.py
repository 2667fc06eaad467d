"""The firmware: measurement in, command out, once per control period.

:func:`build_firmware` returns a :class:`Firmware` for the configured controller:

* :class:`MpcFirmware` (``mpc_position`` and ``mpc_speed_p``): EKF + FCS-MPC,
  answering each measurement with a :class:`~firmware_model.signals.GateCommand`.
* :class:`~firmware_model.foc.FocFirmware` (``foc``): cascade FOC + SVPWM,
  answering with a :class:`~firmware_model.signals.PwmCommand`.

Timing (docs/design/spec.md §3, the plant follows it exactly). The ``k``-th call of ``step``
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

Examples
--------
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

from typing import TYPE_CHECKING, Protocol

from firmware_model import ekf as _ekf
from firmware_model import load_observer as _lo
from firmware_model import mpc as _mpc
from firmware_model import workspace as _w
from firmware_model.clock import busy_wait
from firmware_model.config import ControllerKind, FirmwareConfig
from firmware_model.foc import FocFirmware
from firmware_model.jit import JIT, float_buffer, int_buffer, kernel
from firmware_model.ramp import RampGenerator
from firmware_model.signals import Command, FirmwareLog, GateCommand, Measurement
from firmware_model.transforms import state_voltages

if TYPE_CHECKING:
    from collections.abc import Sequence

    from firmware_model.config import ProfileEntry
    from firmware_model.jit import FloatBuffer, IntBuffer
    from firmware_model.predictor import State

# MPC-specific float fields (after the common header of firmware_model.workspace)
_W = _w.COMMON_END  # w1..w4 (w1 unused by P+MPC)
_KP = _W + 4  # P position gain of P+MPC, 1/s
_UAB = _KP + 1  # alpha-beta voltage of states 0..7 (16 floats)
assert _UAB + 16 <= _w.SEG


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

    def step(self, meas: Measurement, periods: int = 1) -> Command:
        """Handle the measurement sampled ``periods`` control periods after the previous one
        (1 = none lost; the time base advances by it); return the command (counter echoed)."""
        ...

    @property
    def gaps(self) -> tuple[int, int]:
        """``(gaps, periods)``: measurement gaps bridged since reset and periods they spanned."""
        ...

    @property
    def steps(self) -> int:
        """Steps handled since the last reset (the time base: ``t_k = k * period``)."""
        ...

    def set_profile(self, program: Sequence[ProfileEntry]) -> None:
        """Replace the reference program."""
        ...

    @property
    def profile(self) -> tuple[tuple[float, float, float, float], ...]:
        """The reference segments in use."""
        ...

    def idle(self, meas: Measurement, periods: int = 1) -> Command:
        """A disabled step (no control; the disabled command); ``periods`` as :meth:`step`."""
        ...

    def restart(self, meas: Measurement) -> float:
        """Restart the estimator at this step; the measured position, rad."""
        ...

    def reset(self) -> None:
        """Back to the state before the first step (``k = 0``)."""
        ...


@kernel
def mpc_step(ws: FloatBuffer, iw: IntBuffer, i_a_code: int, i_b_code: int,  # noqa: PLR0917
             encoder_count: int, periods: int) -> int:
    """One step of the MPC firmware on its workspace; returns the switching state.

    The body of :meth:`MpcFirmware.step` (compiled as one function when numba is on).
    ``periods`` = control periods since the previous measurement (its counter gap; 1
    when none was lost): the time base and the estimate advance by that many periods,
    the lost ones with the vector the power stage held.
    """
    k = iw[_w.K]
    mp = _w.model_tuple(ws)
    dt = mp[8]
    y = _w.measured_outputs(ws, iw, i_a_code, i_b_code, encoder_count)
    theta_m = y[2]
    prev = iw[_w.VEC]
    q = (ws[_w.Q], ws[_w.Q + 1], ws[_w.Q + 2], ws[_w.Q + 3])
    P = _w.read_cov(ws, _w.P)
    delay = iw[_w.DELAY]
    # what acts over a period no fresh command reached: the last vector, or none (000)
    missed = prev if iw[_w.MISSED_HOLDS] != 0 else 0
    first = iw[_w.INIT] != 0
    if first:  # first step (or first after a restart): start from y
        x: State = (y[0], y[1], 0.0, theta_m, 0.0)
        iw[_w.INIT] = 0
        if periods > 1:  # a gap right before a restart: nothing to bridge, the time base
            k += periods - 1  # still advances by it
            iw[_w.GAPS] += 1
            iw[_w.GAP_PERIODS] += periods - 1
    else:
        x = _w.read_state(ws, _w.X)
        if periods > 1:  # lost measurements: bridge them with what the stage applied
            # delay 0: the lost steps' periods had no fresh command; delay 1: the first
            # one still had the last vector (computed before the loss), the rest none
            first = prev if delay != 0 else missed
            x, P = _ekf.bridge(x, P, ws[_UAB + 2 * first], ws[_UAB + 2 * first + 1], mp, q, 1)
            if periods > 2:
                x, P = _ekf.bridge(x, P, ws[_UAB + 2 * missed], ws[_UAB + 2 * missed + 1],
                                   mp, q, periods - 2)
            if delay != 0:
                prev = missed  # the period after the gap has no fresh command either
            k += periods - 1
            iw[_w.GAPS] += 1
            iw[_w.GAP_PERIODS] += periods - 1
    # --- EKF correction at t_k
    x_c, P_c = _ekf.correct(x, P, y, (ws[_w.R], ws[_w.R + 1]))
    nseg = iw[_w.NSEG]
    t_b = k * dt if delay == 0 else (k + 1) * dt
    # the two-mode load observer: the firmware's load-torque estimate (log, telemetry);
    # the MPC predicts with the EKF's own t_load, which also takes up the model's errors
    observer = iw[_w.OBS_ON] != 0
    t_load = 0.0
    if observer:
        if first:
            _lo.start(ws, iw, _w.OBS, _w.OBS_FILL, iw[_w.ENC_TOTAL], y[1])
        else:
            t_load = _lo.step(ws, iw, _w.OBS, _w.OBS_FILL, iw[_w.OBS_BACK], iw[_w.ENC_TOTAL],
                              y[1], periods)
    # the period the command acts over: the load state's variance grows by the J
    # error a step of the reference's acceleration there can reveal
    q = (q[0], q[1], q[2], _w.load_variance(ws, nseg, t_b, dt))
    if delay == 0:
        base = x_c
    else:
        u_a = ws[_UAB + 2 * prev]
        u_b = ws[_UAB + 2 * prev + 1]
        base, F = _ekf.predict_with_jacobian(x_c, u_a, u_b, mp)
        _w.write_cov(ws, _w.P, _ekf.propagate_covariance(P_c, F, q))
    # --- FCS-MPC over [t_b, t_b + T] against references at t_b + T
    theta_ref, omega_ref, alpha_ref = _w.reference_at(ws, iw, t_b + dt)
    i_max = ws[_w.I_MAX]
    u_dc = ws[_w.U_DC]
    if iw[_w.POSITION] != 0:
        vector, cost = _mpc.select_position(
            base,
            (theta_ref, omega_ref, alpha_ref),
            prev,
            mp,
            (ws[_W], ws[_W + 1], ws[_W + 2], ws[_W + 3]),
            i_max,
            u_dc,
        )
    else:
        theta_b = _w.reference_at(ws, iw, t_b)[0]
        omega_cmd = omega_ref + ws[_KP] * (theta_b - base[3])
        vector, cost = _mpc.select_speed(
            base, (omega_cmd, alpha_ref), prev, mp, (ws[_W + 1], ws[_W + 2], ws[_W + 3]),
            i_max, u_dc,
        )
    if delay == 0:
        u_a = ws[_UAB + 2 * vector]
        u_b = ws[_UAB + 2 * vector + 1]
        x_next, F = _ekf.predict_with_jacobian(x_c, u_a, u_b, mp)
        _w.write_state(ws, _w.X, x_next)
        _w.write_cov(ws, _w.P, _ekf.propagate_covariance(P_c, F, q))
    else:
        _w.write_state(ws, _w.X, base)
    _w.write_state(ws, _w.XC, x_c)
    _w.write_cov(ws, _w.PC, P_c)
    iw[_w.VEC] = vector
    ws[_w.LOG + 8] = cost
    iw[_w.K] = k + 1
    _w.store_log(ws, iw, k * dt, False)
    if observer:
        ws[_w.LOG + 5] = t_load
    return vector


class MpcFirmware(_w.WorkspaceFirmware):
    """EKF + FCS-MPC firmware (paper Fig. 1 position, Fig. 2 P+speed).

    Per step: decode the codes, EKF correction with ``y = [i_d, i_q, theta]``,
    (delay 1: predict to ``t_{k+1}`` with the applied vector), choose the vector by
    cost (17), EKF prediction with the vector that acts next. The step runs as one
    kernel, :func:`mpc_step`, over the flat workspace of
    :mod:`firmware_model.workspace` (compiled when numba is available).

    Parameters
    ----------
    cfg : FirmwareConfig
        ``kind`` must be ``MPC_POSITION`` or ``MPC_SPEED_P``; ``weights`` set.

    Raises
    ------
    ValueError
        For a FOC config.
    """

    __slots__ = ("_cfg", "_extra", "_iw", "_ws")

    def __init__(self, cfg: FirmwareConfig) -> None:
        if cfg.kind is ControllerKind.FOC or cfg.weights is None:
            raise ValueError("MpcFirmware needs an MPC config with weights")
        self._cfg = cfg
        self._extra = cfg.extra_compute_delay
        ramp = RampGenerator(cfg.moves, theta0=cfg.encoder_offset)
        segments = ramp.segments
        w = cfg.weights
        t = cfg.ekf
        back = _lo.back_steps(cfg.t_s)
        observer = t.q_t_load_quiet > 0.0
        values = [0.0] * (_w.OBS + (_lo.block_size(back) if observer else 0))
        ints = [0] * _w.INT_SIZE
        _w.estimator_values(values, ints, cfg, cfg.t_s, 1.0)
        if observer:
            values[_w.OBS:_w.OBS + _lo.RING] = _lo.parameters(cfg, t)
        values[_W:_W + 4] = (w.w1, w.w2, w.w3, w.w4)
        values[_KP] = cfg.position_kp
        values[_UAB:_UAB + 16] = [v for pair in state_voltages(cfg.u_dc) for v in pair]
        ints[_w.POSITION] = 1 if cfg.kind is ControllerKind.MPC_POSITION else 0
        ints[_w.OBS_ON] = 1 if observer else 0
        ints[_w.OBS_BACK] = back
        _w.add_stimuli(values, ints, cfg.stimuli)
        self._ws = float_buffer(values)
        self._iw = int_buffer(ints)
        _w.write_profile(self._ws, self._iw, segments)
        if JIT:  # compile (or load) the step now, not at the first measurement
            mpc_step(float_buffer(self._ws), int_buffer(self._iw), 0, 0, 0, 1)
        self.reset()

    def _restart_outputs(self) -> None:
        """Vector 000 until the next step chooses one."""
        self._iw[_w.VEC] = 0

    def idle(self, meas: Measurement, periods: int = 1) -> GateCommand:
        """A disabled step: no control, vector 000 with ``enable`` = 0 (the power stage is
        not to be driven: the plant applies its safe state), time base and encoder kept."""
        _w.idle_step(self._ws, self._iw, meas.i_a_code, meas.i_b_code, meas.encoder_count,
                     periods)
        self._iw[_w.VEC] = 0
        return GateCommand(meas.counter, 0, False)

    def step(self, meas: Measurement, periods: int = 1) -> GateCommand:
        """Handle the measurement sampled ``periods`` control periods after the previous one
        (its counter gap; 1 = none lost); return the vector (counter echoed)."""
        vector = mpc_step(self._ws, self._iw, meas.i_a_code, meas.i_b_code, meas.encoder_count,
                          periods)
        if self._extra > 0.0:
            busy_wait(self._extra)
        return GateCommand(meas.counter, vector)  # positional: ~0.1 µs less per step


def build_firmware(cfg: FirmwareConfig) -> Firmware:
    """The firmware for ``cfg.kind``: :class:`MpcFirmware` or ``FocFirmware``."""
    if cfg.kind is ControllerKind.FOC:
        return FocFirmware(cfg)
    return MpcFirmware(cfg)
