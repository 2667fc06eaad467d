"""Two-mode load observer: quiet while nothing happens, fast after a load step.

The EKF of :mod:`firmware_model.ekf` reads the encoder as a Gaussian measurement of the
count's centre, with errors independent from step to step. While the rotor dwells in a
count (standstill, the rotor hunting over 1-3 counts) that error stays the same for many
steps, and the filter's load estimate wanders by far more than the counts allow. This
observer estimates ``x = [theta, omega, T_l]`` of the rotor alone, from the electrical
torque ``k_t i_q`` (the measured current, averaged over the step) and the counts; its
``T_l`` is the MPC firmware's load-torque estimate (log, telemetry). The MPC still
predicts with the EKF's own load state, which also takes up the model's own errors, so
the control is the same with and without the observer:

- **Quiet mode**: the load is a slow random walk (``q_t_load_quiet``, designed for a
  settling time of several ms), so the estimate stays put while nothing happens.
- **Counts as what they are**: a count that did not change says "the angle lies in this
  count" (the prior truncated to it, moment matched); a change of one count says "the
  rotor crossed this edge during the step" (``omega T / 2`` past it, variance
  ``(omega T)^2 / 12`` plus :data:`EDGE_FLOOR_COUNTS` squared); a larger change (speed) is
  read as the count's centre, ``q^2 / 12``.
- **A step is noticed**: when the count's centre lies more than :data:`DETECT_COUNTS`
  counts off the prediction, or a crossed edge more than :data:`FIX_SIGMAS` standard
  deviations off it.
- **and then taken up at once**: the observer goes back :data:`BACK_S` (its state and the
  torques and counts of every step since are kept in a ring), opens the load's variance
  there by ``(BOOST * k_t i_max)^2`` and runs the stored steps again with the fast random
  walk (the EKF's ``q_t_load``), then carries on quiet. The ring is then empty, so the next
  detection can come :data:`BACK_S` later at the earliest.

Workspace block (floats from ``OBS``, ints at the :mod:`~firmware_model.workspace` int
offsets ``OBS_*``):

==========  =====  ===================================================================
offset      size   meaning
==========  =====  ===================================================================
``X``       3      state ``theta`` (rad, the count's frame), ``omega`` (rad/s), ``T_l`` (N*m)
``P``       6      covariance, packed ``(p00, p01, p02, p11, p12, p22)``
``A``       6      ``T, -T^2/2J, 1 - B T/J, -T/J`` (transition), ``T^2/2J, T/J`` (torque)
``QN``      6      per step: ``q_theta``, ``q_omega``, ``q_t_load`` fast (the EKF's), then
                   quiet (``q_t_load_quiet``; the other two scaled by the same frequency)
``CNT``     7      one count (rad), ``q^2/12``, detection threshold (rad), ``FIX_SIGMAS``,
                   boost variance ((N*m)^2), edge floor variance (rad^2), ``k_t`` (N*m/A)
``TAU``     1      ``k_t i_q`` of the previous step, N*m
``RING``    11 n   ``n = back + 1`` entries: corrected ``x`` (3), ``P`` (6) and the count
                   at a step, then the torque over the step that followed
==========  =====  ===================================================================
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from firmware_model.jit import kernel

if TYPE_CHECKING:
    from firmware_model.config import EkfTuning, FirmwareConfig
    from firmware_model.jit import FloatBuffer, IntBuffer

DETECT_COUNTS = 1.0
"""A step when the count's centre lies this many counts off the prediction."""
FIX_SIGMAS = 5.0
"""A step when a crossed edge lies this many standard deviations off the prediction."""
BACK_S = 1.5e-3
"""How far back the observer goes at a step, s (the time a step takes to be noticed)."""
BOOST = 0.3
"""The load's standard deviation opened at a step, as a fraction of ``k_t i_max``."""
EDGE_FLOOR_COUNTS = 0.1
"""Smallest standard deviation of a crossed edge, counts (the torque's model error)."""

X, P, A, QN, CNT, TAU, RING = 0, 3, 9, 15, 21, 28, 29
ENTRY = 11
"""Floats per ring entry."""

_SQRT2 = math.sqrt(2.0)
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)


def block_size(back_steps: int) -> int:
    """Floats the observer needs for a ring of ``back_steps``."""
    return RING + ENTRY * (back_steps + 1)


def back_steps(t_s: float) -> int:
    """Steps :data:`BACK_S` spans at the control step ``t_s``."""
    return max(2, round(BACK_S / t_s))


def parameters(cfg: FirmwareConfig, tuning: EkfTuning) -> list[float]:
    """The block's first :data:`RING` floats for a firmware config (state zero)."""
    m, t_s = cfg.motor, cfg.t_s
    j = m.j_rotor
    k_t = m.k_t
    q = 2.0 * math.pi / cfg.sensors.encoder_counts
    out = [0.0] * RING
    out[A:A + 6] = [t_s, -t_s * t_s / (2.0 * j), 1.0 - m.b_visc * t_s / j, -t_s / j,
                    t_s * t_s / (2.0 * j), t_s / j]
    # the quiet walk: the observer's frequencies scaled by one ratio (firmware_model.design)
    ratio = (tuning.q_t_load_quiet / tuning.q_t_load) ** (1.0 / 6.0)
    out[QN:QN + 6] = [tuning.q_theta, tuning.q_omega, tuning.q_t_load,
                      tuning.q_theta * ratio ** 2, tuning.q_omega * ratio ** 4,
                      tuning.q_t_load_quiet]
    out[CNT:CNT + 7] = [q, q * q / 12.0, DETECT_COUNTS * q, FIX_SIGMAS,
                        (BOOST * k_t * cfg.i_max) ** 2, (EDGE_FLOOR_COUNTS * q) ** 2, k_t]
    return out


@kernel
def _interval(mean: float, var: float, lo: float, hi: float, r_centre: float
              ) -> tuple[float, float]:
    """Gaussian pseudo-measurement ``(y, r)`` equivalent to "the angle lies in [lo, hi)"
    under the prior ``N(mean, var)``: the truncated moments, matched."""
    s = math.sqrt(var)
    a = (lo - mean) / s
    b = (hi - mean) / s
    phi_a = math.exp(-0.5 * a * a) * _INV_SQRT_2PI
    phi_b = math.exp(-0.5 * b * b) * _INV_SQRT_2PI
    z = 0.5 * (math.erf(b / _SQRT2) - math.erf(a / _SQRT2))
    if z < 1e-9:
        return 0.5 * (lo + hi), r_centre
    ratio = (phi_a - phi_b) / z
    mu = mean + s * ratio
    v = var * (1.0 + (a * phi_a - b * phi_b) / z - ratio * ratio)
    if v >= var * (1.0 - 1e-9):
        return mean, 1e30  # the count adds nothing
    r = v * var / (var - v)
    return mean + (mu - mean) * (var + r) / var, r


@kernel
def _reading(ws: FloatBuffer, o: int, count: float, previous: float
             ) -> tuple[float, float, bool]:
    """``(y, r, crossed)``: what the count says about the angle (module doc)."""
    q = ws[o + CNT]
    change = count - previous
    if change == 0.0:
        y, r = _interval(ws[o + X], ws[o + P], count * q, (count + 1.0) * q, ws[o + CNT + 1])
        return y, r, False
    if change in (1.0, -1.0):
        edge = max(count, previous) * q
        w = ws[o + X + 1] * ws[o + A]
        return edge + 0.5 * w, w * w / 12.0 + ws[o + CNT + 5], True
    return (count + 0.5) * q, ws[o + CNT + 1], False


@kernel
def _correct(ws: FloatBuffer, o: int, y: float, r: float) -> None:
    p00, p01, p02 = ws[o + P], ws[o + P + 1], ws[o + P + 2]
    s = p00 + r
    nu = y - ws[o + X]
    ws[o + X] += p00 / s * nu
    ws[o + X + 1] += p01 / s * nu
    ws[o + X + 2] += p02 / s * nu
    ws[o + P] = p00 - p00 * p00 / s
    ws[o + P + 1] = p01 - p00 * p01 / s
    ws[o + P + 2] = p02 - p00 * p02 / s
    ws[o + P + 3] -= p01 * p01 / s
    ws[o + P + 4] -= p01 * p02 / s
    ws[o + P + 5] -= p02 * p02 / s


@kernel
def _predict(ws: FloatBuffer, o: int, torque: float, noise: int) -> None:
    """One step ahead with the mean ``torque`` (N*m); ``noise`` = ``o + QN`` (fast) or
    ``o + QN + 3`` (quiet)."""
    a01, a02, a11, a12 = ws[o + A], ws[o + A + 1], ws[o + A + 2], ws[o + A + 3]
    th, w, tl = ws[o + X], ws[o + X + 1], ws[o + X + 2]
    ws[o + X] = th + a01 * w + a02 * tl + ws[o + A + 4] * torque
    ws[o + X + 1] = a11 * w + a12 * tl + ws[o + A + 5] * torque
    p00, p01, p02 = ws[o + P], ws[o + P + 1], ws[o + P + 2]
    p11, p12, p22 = ws[o + P + 3], ws[o + P + 4], ws[o + P + 5]
    m00 = p00 + a01 * p01 + a02 * p02
    m01 = p01 + a01 * p11 + a02 * p12
    m02 = p02 + a01 * p12 + a02 * p22
    m11 = a11 * p11 + a12 * p12
    m12 = a11 * p12 + a12 * p22
    ws[o + P] = m00 + a01 * m01 + a02 * m02 + ws[noise]
    ws[o + P + 1] = a11 * m01 + a12 * m02
    ws[o + P + 2] = m02
    ws[o + P + 3] = a11 * m11 + a12 * m12 + ws[noise + 1]
    ws[o + P + 4] = m12
    ws[o + P + 5] = p22 + ws[noise + 2]


@kernel
def start(ws: FloatBuffer, iw: IntBuffer, o: int, i_prev: int, count: int,  # noqa: PLR0917
          i_q: float) -> None:
    """Start from the count ``count`` (multi-turn) with no load, the ring empty.

    ``i_prev`` is the int offset of ``(fill, head, previous count)``."""
    q = ws[o + CNT]
    ws[o + X] = (count + 0.5) * q
    ws[o + X + 1] = 0.0
    ws[o + X + 2] = 0.0
    ws[o + P] = ws[o + CNT + 1]
    ws[o + P + 1] = 0.0
    ws[o + P + 2] = 0.0
    ws[o + P + 3] = 1.0
    ws[o + P + 4] = 0.0
    ws[o + P + 5] = 1.0
    ws[o + TAU] = ws[o + CNT + 6] * i_q
    iw[i_prev] = 0
    iw[i_prev + 1] = 0
    iw[i_prev + 2] = count


@kernel
def _push(ws: FloatBuffer, iw: IntBuffer, o: int, i_prev: int, back: int,  # noqa: PLR0917
          count: int) -> None:
    """Store the corrected state and the count of this step in the ring."""
    n = back + 1
    head = iw[i_prev + 1]
    e = o + RING + ENTRY * head
    for i in range(9):
        ws[e + i] = ws[o + X + i]
    ws[e + 9] = float(count)
    iw[i_prev + 1] = (head + 1) % n
    if iw[i_prev] < n:
        iw[i_prev] += 1


@kernel
def step(ws: FloatBuffer, iw: IntBuffer, o: int, i_prev: int, back: int,  # noqa: PLR0917
         count: int, i_q: float, periods: int) -> float:
    """Advance to this measurement (``periods`` control periods after the last) and
    correct with its count; returns ``T_l``, N*m.

    ``count`` is the multi-turn encoder count, ``i_q`` the measured q current, A. Over a
    gap (``periods > 1``) the torque is held and the ring emptied (no re-run across it)."""
    torque_now = ws[o + CNT + 6] * i_q
    torque = 0.5 * (ws[o + TAU] + torque_now)  # the mean over the step
    ws[o + TAU] = torque_now
    n = back + 1
    if iw[i_prev] > 0:  # the step that led here, for a re-run
        last = (iw[i_prev + 1] - 1) % n
        ws[o + RING + ENTRY * last + 10] = torque
    for _ in range(periods):
        _predict(ws, o, torque, o + QN + 3)
    if periods > 1:  # no re-run across a gap
        iw[i_prev] = 0
    previous = iw[i_prev + 2]
    iw[i_prev + 2] = count
    c = float(count)
    y, r, crossed = _reading(ws, o, c, float(previous))
    q = ws[o + CNT]
    off_centre = (c + 0.5) * q - ws[o + X]
    s = ws[o + P] + r
    innovation = y - ws[o + X]
    _correct(ws, o, y, r)
    _push(ws, iw, o, i_prev, back, count)
    noticed = abs(off_centre) > ws[o + CNT + 2] or (
        crossed and abs(innovation) > ws[o + CNT + 3] * math.sqrt(s))
    if noticed and iw[i_prev] == n:
        # back to the oldest stored step, the load let loose there, the steps again
        first = iw[i_prev + 1]  # the oldest entry (the ring is full)
        e = o + RING + ENTRY * first
        for i in range(9):
            ws[o + X + i] = ws[e + i]
        ws[o + P + 5] += ws[o + CNT + 4]
        for j in range(back):
            e = o + RING + ENTRY * ((first + j) % n)
            e_next = o + RING + ENTRY * ((first + j + 1) % n)
            _predict(ws, o, ws[e + 10], o + QN)
            y2, r2, _c = _reading(ws, o, ws[e_next + 9], ws[e + 9])
            _correct(ws, o, y2, r2)
        iw[i_prev] = 0
        iw[i_prev + 1] = 0
    t_load: float = ws[o + X + 2]
    return t_load
