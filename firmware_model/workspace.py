"""Flat state of a firmware instance: the layout its compiled step kernel works on.

A firmware keeps everything its step needs in two flat buffers (see
:mod:`firmware_model.jit`): floats ``ws`` and ints ``iw``, indexed by the offsets
below. Both MPC and FOC share the header up to :data:`COMMON_END`, so the log and
the state estimate are read the same way for either.

=============  =====  ==========================================================
float offset   size   meaning
=============  =====  ==========================================================
``MP``         9      model parameters ``(r_s, l_d, l_q, psi_p, p, J, B, k_t, T)``
``X``          5      predicted state for the next measurement
``P``          15     its covariance (packed upper triangle, :data:`ekf.Cov`)
``XC``         5      corrected state at ``t_k`` of the last step
``PC``         15     its covariance
``LOG``        9      :class:`~firmware_model.signals.FirmwareLog` fields in order
``Q``, ``R``   4, 2   process and measurement noise
``LSB``        1      A per ADC code
``RAD``        1      rad per encoder count
``U_DC``       1      DC-link voltage, V
``I_MAX``      1      current limit, A
``ENC_OFF``    1      encoder offset the firmware believes, mechanical rad: added to
                      the decoded angle and to the ramp's positions, so it shifts only
                      the electrical (Park) angle, not the position loop
``J_EPS``      1      ``j_uncertainty * J``, kg*m^2: the load-torque error an
                      acceleration step of the reference can reveal per rad/s^2
                      (:func:`load_variance`)
=============  =====  ==========================================================

Variant fields follow (:mod:`firmware_model.firmware`, :mod:`firmware_model.foc`),
then the ramp generator's segments (4 floats each, ``iw[NSEG]`` of them) from
``ws[SEG]``.

================  ===============================================================
int offset        meaning
================  ===============================================================
``K``             steps handled since reset
``VEC``           last switching state (MPC)
``DELAY``         actuation delay, 0 or 1
``POSITION``      1: full MPC position control, 0: P + MPC speed
``ENC_LAST``      last encoder reading (-1 before the first)
``ENC_TOTAL``     multi-turn count
``ENC_N``         counts per revolution
``NSEG``          number of ramp segments
``CODES``         3 duty codes applied last (FOC)
``GAPS``          measurement gaps bridged since reset (counter jumps > 1)
``GAP_PERIODS``   control periods those gaps spanned without a measurement
``MISSED_HOLDS``  1: a period without a fresh command holds the last one; 0: no voltage
``INIT``          1: initialise the estimate from the next measurement (first step,
                  and after a restart of a drive being re-enabled)
``OBS_ON``        1: the two-mode load observer supplies the logged ``t_load_hat`` (MPC), 0: the
                  EKF's own
``OBS_BACK``      the observer's ring, steps
``OBS_FILL``      the observer's ring fill, head and previous count (3 ints)
``STIM_OFF``      first float of the frequency-response stimulus rows
                  (:mod:`firmware_model.stimulus`)
``STIM_N``        number of stimulus rows (0: none, the step does no stimulus work)
``STIM_PROBE``    FOC: what the log's ``cost`` field records while a stimulus runs:
                  0 nothing (NaN), 1 the total ``i_q`` reference, 2 the total ``u_q``
================  ===============================================================
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, ClassVar

from firmware_model import ekf as _ekf
from firmware_model.jit import kernel, to_list
from firmware_model.predictor import model_params
from firmware_model.ramp import RampGenerator, evaluate_ramp
from firmware_model.sensors import EncoderUnwrapper, unwrap_count
from firmware_model.signals import FirmwareLog
from firmware_model.stimulus import I_Q_REF, ROW, U_Q, flatten, stimulus_at

if TYPE_CHECKING:
    from collections.abc import Sequence

    from firmware_model.config import FirmwareConfig, ProfileEntry
    from firmware_model.ekf import Cov
    from firmware_model.jit import FloatBuffer, IntBuffer
    from firmware_model.predictor import ModelParams, State
    from firmware_model.signals import Measurement

_SQRT3 = math.sqrt(3.0)

MP, X, P, XC, PC, LOG, Q, R = 0, 9, 14, 29, 34, 49, 58, 62
LSB, RAD, U_DC, I_MAX, ENC_OFF, J_EPS = 64, 65, 66, 67, 68, 69
COMMON_END = 70
SEG = 96
"""First float of the ramp segments (room for the variant fields before it)."""

K, VEC, DELAY, POSITION, ENC_LAST, ENC_TOTAL, ENC_N, NSEG, CODES = 0, 1, 2, 3, 4, 5, 6, 7, 8
GAPS, GAP_PERIODS, MISSED_HOLDS = 11, 12, 13
INIT = 14
OBS_ON, OBS_BACK, OBS_FILL = 15, 16, 17
"""Two-mode load observer (:mod:`firmware_model.load_observer`): on (1) or not, its ring's
steps, and from ``OBS_FILL`` its ``(fill, head, previous count)``."""
STIM_OFF, STIM_N, STIM_PROBE = 20, 21, 22
"""Frequency-response stimulus (:mod:`firmware_model.stimulus`): its rows' offset in ``ws``,
their number and (FOC) the probed signal."""
PROBE_NONE, PROBE_I_Q_REF, PROBE_U_Q = 0, 1, 2
INT_SIZE = 23

MAX_SEGMENTS = 256
"""Room for reference segments in ``ws`` (a drive's program is rebuilt into it)."""
OBS = SEG + 4 * MAX_SEGMENTS
"""First float of the two-mode load observer's block (after the segments)."""

LOG_SIZE = 9


@kernel
def store_log(ws: FloatBuffer, iw: IntBuffer, t: float, t_load_nan: bool) -> None:
    """Fill ``ws[LOG:]`` with the references at ``t`` and the corrected state ``ws[XC:]``.

    The cost (``ws[LOG + 8]``) is left as the step wrote it.
    """
    theta_ref, omega_ref, alpha_ref = reference_at(ws, iw, t)
    ws[LOG] = theta_ref - ws[ENC_OFF]  # back from the firmware's frame to the encoder's
    ws[LOG + 1] = omega_ref
    ws[LOG + 2] = alpha_ref
    ws[LOG + 3] = ws[XC + 3] - ws[ENC_OFF]
    ws[LOG + 4] = ws[XC + 2]
    ws[LOG + 5] = math.nan if t_load_nan else ws[XC + 4]
    ws[LOG + 6] = ws[XC]
    ws[LOG + 7] = ws[XC + 1]


@kernel
def reference_at(ws: FloatBuffer, iw: IntBuffer, t: float) -> tuple[float, float, float]:
    """``(theta_ref, omega_ref, alpha_ref)`` at ``t``: the ramp plus the stimulus at the
    reference points (:mod:`firmware_model.stimulus`; nothing to add without one)."""
    theta_ref, omega_ref, alpha_ref = evaluate_ramp(ws, SEG, iw[NSEG], t)
    n = iw[STIM_N]
    if n > 0:
        d = stimulus_at(ws, iw[STIM_OFF], n, t)
        theta_ref += d[0]
        omega_ref += d[1]
    return theta_ref, omega_ref, alpha_ref


@kernel
def read_state(ws: FloatBuffer, off: int) -> State:
    """The 5-float state at ``ws[off:]``."""
    return (ws[off], ws[off + 1], ws[off + 2], ws[off + 3], ws[off + 4])


@kernel
def read_cov(ws: FloatBuffer, off: int) -> Cov:
    """The packed covariance at ``ws[off:]``."""
    return (ws[off], ws[off + 1], ws[off + 2], ws[off + 3], ws[off + 4], ws[off + 5],
            ws[off + 6], ws[off + 7], ws[off + 8], ws[off + 9], ws[off + 10], ws[off + 11],
            ws[off + 12], ws[off + 13], ws[off + 14])


@kernel
def write_state(ws: FloatBuffer, off: int, x: State) -> None:
    """Store a state at ``ws[off:]``."""
    ws[off], ws[off + 1], ws[off + 2], ws[off + 3], ws[off + 4] = x


@kernel
def write_cov(ws: FloatBuffer, off: int, P: Cov) -> None:
    """Store a packed covariance at ``ws[off:]``."""
    (ws[off], ws[off + 1], ws[off + 2], ws[off + 3], ws[off + 4], ws[off + 5], ws[off + 6],
     ws[off + 7], ws[off + 8], ws[off + 9], ws[off + 10], ws[off + 11], ws[off + 12],
     ws[off + 13], ws[off + 14]) = P


@kernel
def model_tuple(ws: FloatBuffer) -> ModelParams:
    """The kernels' :data:`~firmware_model.predictor.ModelParams` from ``ws[MP:]``."""
    return (ws[0], ws[1], ws[2], ws[3], ws[4], ws[5], ws[6], ws[7], ws[8])


@kernel
def measured_outputs(
    ws: FloatBuffer, iw: IntBuffer, i_a_code: int, i_b_code: int, encoder_count: int
) -> tuple[float, float, float]:
    """``y = (i_d, i_q, theta)`` from the raw codes (Park at the measured angle); unwraps.

    The angle is the centre of the multi-turn count, ``(count + 1/2) * 2 pi / N``: an
    encoder reads ``floor(theta N / 2 pi)``, so the count's lower edge would be biased
    by -1/2 count (-4.8e-5 rad at 2^16 counts).
    """
    lsb = ws[LSB]
    i_a = i_a_code * lsb
    i_beta = (i_a + 2.0 * i_b_code * lsb) / _SQRT3
    total = unwrap_count(iw[ENC_LAST], iw[ENC_TOTAL], encoder_count, iw[ENC_N])
    iw[ENC_LAST] = encoder_count
    iw[ENC_TOTAL] = total
    theta_m = (total + 0.5) * ws[RAD] + ws[ENC_OFF]  # centre of the count (encoder floors)
    ang = ws[4] * theta_m
    c = math.cos(ang)
    s = math.sin(ang)
    return i_a * c + i_beta * s, -i_a * s + i_beta * c, theta_m


@kernel
def load_variance(ws: FloatBuffer, nseg: int, t: float, dt: float) -> float:
    """Process variance of ``t_load`` over ``[t, t + dt]``, (N*m)^2.

    The random walk ``q_t_load`` plus ``(j_uncertainty J d_alpha)^2`` where the
    reference's acceleration steps by ``d_alpha`` over the interval: a firmware whose J
    is off by ``j_uncertainty`` (relative) sees that step as a load step of up to
    ``j_uncertainty J d_alpha`` (the acceleration feed-forward is short by it), so the
    load state is let loose at the ramp's corners instead of catching up at the
    random walk's pace.
    """
    jump: float = ws[J_EPS] * (evaluate_ramp(ws, SEG, nseg, t + dt)[2]
                               - evaluate_ramp(ws, SEG, nseg, t)[2])
    q_t_load: float = ws[Q + 3]
    return q_t_load + jump * jump


def write_profile(ws: FloatBuffer, iw: IntBuffer,
                  segments: tuple[tuple[float, float, float, float], ...]) -> None:
    """Store reference segments at ``ws[SEG:]`` and their number in ``iw[NSEG]``.

    Raises
    ------
    ValueError
        More than :data:`MAX_SEGMENTS` segments.
    """
    if len(segments) > MAX_SEGMENTS:
        raise ValueError(f"reference program of {len(segments)} segments: at most "
                         f"{MAX_SEGMENTS}")
    j = SEG
    for seg in segments:
        for v in seg:
            ws[j] = float(v)
            j += 1
    iw[NSEG] = len(segments)


def idle_step(ws: FloatBuffer, iw: IntBuffer, i_a_code: int, i_b_code: int,  # noqa: PLR0917
              encoder_count: int, periods: int = 1) -> float:
    """One step of a disabled drive: follow the encoder, keep the time base, log.

    ``periods`` = control periods since the previous measurement (the counter time base,
    as the kernels): a gap advances the time base by it and is counted.

    The log holds the references at ``t_k`` and the measured position as ``theta_hat``
    (both in the encoder's frame, as :func:`store_log`); speed and load estimates are NaN
    (the estimator does not run). Returns the measured position in the firmware's frame,
    rad.
    """
    k = iw[K]
    dt = ws[8]
    theta_m = measured_outputs(ws, iw, i_a_code, i_b_code, encoder_count)[2]
    if periods > 1:
        k += periods - 1
        iw[GAPS] += 1
        iw[GAP_PERIODS] += periods - 1
    iw[K] = k + 1
    theta_ref, omega_ref, alpha_ref = evaluate_ramp(ws, SEG, iw[NSEG], k * dt)
    ws[LOG], ws[LOG + 1], ws[LOG + 2] = theta_ref - ws[ENC_OFF], omega_ref, alpha_ref
    ws[LOG + 3] = theta_m - ws[ENC_OFF]
    ws[LOG + 4] = math.nan
    ws[LOG + 5] = math.nan
    ws[LOG + 8] = math.nan
    return float(theta_m)


def add_stimuli(values: list[float], ints: list[int], rows: Sequence[Sequence[float]]) -> None:
    """Append the stimulus ``rows`` (:mod:`firmware_model.stimulus`) to a firmware's initial
    float buffer ``values`` and point ``ints`` at them (nothing for no rows).

    The FOC log's ``cost`` then records the total ``u_q`` (with a ``u_q`` component) or
    the total ``i_q`` reference (:data:`STIM_PROBE`).
    """
    if not rows:
        return
    ints[STIM_OFF] = len(values)
    ints[STIM_N] = len(rows)
    points = {row[0] for row in rows}
    ints[STIM_PROBE] = (PROBE_U_Q if U_Q in points
                        else PROBE_I_Q_REF if I_Q_REF in points else PROBE_NONE)
    values.extend(flatten(rows))
    assert len(values) == ints[STIM_OFF] + ROW * len(rows)


def read_block(ws: FloatBuffer, start: int, size: int) -> tuple[float, ...]:
    """``size`` floats from ``start`` as a tuple of Python floats."""
    return tuple(to_list(ws, start, start + size))


def estimator_values(values: list[float], ints: list[int], cfg: FirmwareConfig,
                     dt: float, q_scale: float) -> None:
    """Write what both firmware variants' estimators and limits take from ``cfg`` into a
    new workspace's ``values`` and ``ints``: the model over ``dt``, the EKF's covariances
    (process noise times ``q_scale``: ``(dt / t_s)^2`` keeps FOC's observer, in seconds,
    that of t_s), the sensor scales, the limits, the delay and the missed-command rule."""
    t = cfg.ekf
    values[MP:MP + 9] = model_params(cfg.motor, dt)
    values[Q:Q + 4] = (t.q_i * q_scale, t.q_omega * q_scale, t.q_theta * q_scale,
                       t.q_t_load * q_scale)
    values[R:R + 2] = (t.r_i, t.r_theta)
    values[LSB] = cfg.sensors.adc_lsb
    values[RAD] = EncoderUnwrapper(cfg.sensors.encoder_counts).radians_per_count
    values[ENC_OFF] = cfg.encoder_offset
    values[J_EPS] = t.j_uncertainty * cfg.motor.j_rotor
    values[U_DC] = cfg.u_dc
    values[I_MAX] = cfg.i_max
    ints[DELAY] = cfg.actuation_delay_steps
    ints[MISSED_HOLDS] = 1 if cfg.missed_holds else 0
    ints[ENC_N] = cfg.sensors.encoder_counts


class WorkspaceFirmware:
    """What both firmware variants offer over their workspace (``_ws``, ``_iw``, ``_cfg``
    set by the variant's constructor): reset and restart, the reference program, the gap
    counters, the log and the state estimate. A variant sets :attr:`_PWM` and writes its
    own outputs at a restart (:meth:`_restart_outputs`)."""

    __slots__ = ()
    _PWM: ClassVar[bool] = False
    """True: PWM duties (FOC; the log's ``t_load_hat`` is NaN), False: gate vectors (MPC)."""
    _cfg: FirmwareConfig
    _ws: FloatBuffer
    _iw: IntBuffer

    @property
    def config(self) -> FirmwareConfig:
        """The configuration it was built from."""
        return self._cfg

    @property
    def kernel_state(self) -> tuple[FloatBuffer, IntBuffer]:
        """The workspace ``(ws, iw)`` the variant's step kernel advances (shared, not a
        copy)."""
        return self._ws, self._iw

    def reset(self) -> None:
        """Back to the state before the first step (FOC: integrators zero, duties 50 %)."""
        ws, iw = self._ws, self._iw
        iw[K] = 0
        iw[GAPS] = 0
        iw[GAP_PERIODS] = 0
        iw[ENC_LAST] = -1
        iw[ENC_TOTAL] = 0
        self._restart_estimator()
        store_log(ws, iw, 0.0, self._PWM)

    def _restart_outputs(self) -> None:
        """The variant's outputs and controller state at a restart (none here)."""

    def _restart_estimator(self) -> None:
        """The estimate re-initialised from the next measurement, the outputs restarted."""
        ws, iw = self._ws, self._iw
        self._restart_outputs()
        iw[INIT] = 1
        P0 = _ekf.initial_covariance(self._cfg.ekf)
        for i in range(5):
            ws[X + i] = 0.0
            ws[XC + i] = 0.0
        for i in range(15):
            ws[P + i] = P0[i]
            ws[PC + i] = P0[i]
        ws[LOG + 8] = math.nan

    def restart(self, meas: Measurement) -> float:
        """Restart the estimator (FOC: and the integrators) from ``meas`` at this step, the
        time base kept; returns the measured position, rad (the drive holds its reference
        there)."""
        theta = measured_outputs(self._ws, self._iw, meas.i_a_code, meas.i_b_code,
                                 meas.encoder_count)[2]
        self._restart_estimator()
        return float(theta)

    @property
    def steps(self) -> int:
        """Control periods since the last reset (steps handled plus periods bridged)."""
        return int(self._iw[K])

    @property
    def log(self) -> FirmwareLog:
        """References at ``t_k``, corrected estimates at ``t_k``, the winning cost (FOC:
        cost NaN, and ``t_load_hat`` NaN as docs/design/spec.md §5 fixes it; the estimate the
        speed loop feeds forward is in :attr:`state_estimate`)."""
        return FirmwareLog(*read_block(self._ws, LOG, LOG_SIZE))

    def set_profile(self, program: Sequence[ProfileEntry]) -> None:
        """Replace the reference program (a drive's moves; effective from the next step)."""
        write_profile(self._ws, self._iw,
                      RampGenerator(program, theta0=self._cfg.encoder_offset).segments)

    @property
    def profile(self) -> tuple[tuple[float, float, float, float], ...]:
        """The reference segments ``(t s, theta rad, omega rad/s, alpha rad/s^2)`` in use,
        in the firmware's frame (positions include its believed encoder offset)."""
        n = int(self._iw[NSEG])
        flat = read_block(self._ws, SEG, 4 * n)
        return tuple((flat[4 * i], flat[4 * i + 1], flat[4 * i + 2], flat[4 * i + 3])
                     for i in range(n))

    @property
    def gaps(self) -> tuple[int, int]:
        """``(gaps, periods)``: measurement gaps bridged since reset and periods they spanned."""
        return int(self._iw[GAPS]), int(self._iw[GAP_PERIODS])

    @property
    def state_estimate(self) -> tuple[State, Cov]:
        """Corrected EKF estimate at ``t_k`` of the last step and its covariance."""
        x: State = read_block(self._ws, XC, 5)  # type: ignore[assignment]
        P: Cov = read_block(self._ws, PC, 15)  # type: ignore[assignment]
        return x, P
