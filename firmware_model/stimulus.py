"""Frequency-response stimuli the firmware adds at an injection point (pure, compiled).

A stimulus is a list of *components*, each a row of :data:`ROW` floats in the firmware's
workspace (``ws[iw[STIM_OFF]:]``, ``iw[STIM_N]`` rows; none = no work at all):

==========  ==================================================================
``point``   where it is added: :data:`THETA_REF` (rad), :data:`OMEGA_REF` (rad/s),
            :data:`I_Q_REF` (A, FOC), :data:`U_Q` (V, FOC's output)
``kind``    :data:`SINE`, :data:`LIN_CHIRP`, :data:`LOG_CHIRP` or :data:`OFFSET`
``amp``     amplitude in the point's unit (an offset's value)
``f0 f1``   frequency, Hz (a chirp sweeps ``f0`` to ``f1`` over its window); an
            offset's ramp time, s (it rises linearly to ``amp`` over ``f0``)
``phase``   rad at the window's start
``t0 t1``   window, s of the firmware's time base (``k T``): zero outside it
==========  ==================================================================

A stepped sine is a sequence of sine windows, a multisine several sines sharing one
window (Schroeder phases are chosen by the bench, :mod:`hil.stimuli.stimulus`).

At ``omega_ref`` the position reference takes the stimulus's integral too (the position
that speed implies), so the position loop follows the speed change instead of fighting
it; the integral is exact for sines and offsets and the slowly-varying approximation
``-A cos(phi) / phi'`` for chirps. After its window a component leaves that integral
(the position offset it built up) in place. No acceleration feed-forward is added: the
stimulus probes the feedback loops.

Examples
--------
>>> from firmware_model.jit import float_buffer
>>> ws = float_buffer([THETA_REF, SINE, 0.01, 50.0, 0.0, 0.0, 0.0, 1.0])
>>> d = stimulus_at(ws, 0, 1, 0.005)  # a quarter period of 50 Hz: the crest
>>> round(d[0], 12), d[1:]
(0.01, (0.0, 0.0, 0.0))
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from firmware_model.jit import kernel

if TYPE_CHECKING:
    from collections.abc import Sequence

    from firmware_model.jit import FloatBuffer

THETA_REF, OMEGA_REF, I_Q_REF, U_Q = 0.0, 1.0, 2.0, 3.0
"""Injection points (row field ``point``)."""
SINE, LIN_CHIRP, LOG_CHIRP, OFFSET = 0.0, 1.0, 2.0, 3.0
"""Component kinds (row field ``kind``)."""
ROW = 8
"""Floats per component row."""
POINT_NAMES = {"theta_ref": THETA_REF, "omega_ref": OMEGA_REF, "i_q_ref": I_Q_REF, "u_q": U_Q}
"""The firmware's injection points by name."""

_TWO_PI = 2.0 * math.pi


@kernel
def _component(ws: FloatBuffer, j: int, t: float) -> tuple[float, float]:
    """``(value, integral)`` of the component at ``ws[j:]`` at time ``t`` (s)."""
    kind = ws[j + 1]
    amp = ws[j + 2]
    f0 = ws[j + 3]
    f1 = ws[j + 4]
    phase = ws[j + 5]
    t0 = ws[j + 6]
    t1 = ws[j + 7]
    if t < t0:
        return 0.0, 0.0
    inside = t < t1
    tau = t - t0 if inside else t1 - t0
    if kind == OFFSET:  # ramps in linearly over f0 seconds (0: a step)
        if tau < f0:
            return (amp * tau / f0 if inside else 0.0), 0.5 * amp * tau * tau / f0
        return (amp if inside else 0.0), amp * (tau - 0.5 * f0)
    if kind == SINE:
        ph = _TWO_PI * f0 * tau + phase
        w = _TWO_PI * f0
        integral = amp * (math.cos(phase) - math.cos(ph)) / w
    else:
        span = t1 - t0
        if kind == LIN_CHIRP:
            ph = _TWO_PI * (f0 * tau + 0.5 * (f1 - f0) * tau * tau / span) + phase
            fi = f0 + (f1 - f0) * tau / span
        else:
            rate = math.log(f1 / f0) / span
            ph = _TWO_PI * f0 * math.expm1(rate * tau) / rate + phase
            fi = f0 * math.exp(rate * tau)
        integral = amp * (math.cos(phase) / (_TWO_PI * f0) - math.cos(ph) / (_TWO_PI * fi))
    return (amp * math.sin(ph) if inside else 0.0), integral


@kernel
def stimulus_at(ws: FloatBuffer, off: int, n: int, t: float
                ) -> tuple[float, float, float, float]:
    """What the ``n`` components at ``ws[off:]`` add at ``t`` (s):
    ``(d_theta_ref rad, d_omega_ref rad/s, d_i_q_ref A, d_u_q V)``."""
    d_theta = 0.0
    d_omega = 0.0
    d_iq = 0.0
    d_uq = 0.0
    for i in range(n):
        j = off + i * ROW
        value, integral = _component(ws, j, t)
        point = ws[j]
        if point == THETA_REF:
            d_theta += value
        elif point == OMEGA_REF:
            d_omega += value
            d_theta += integral
        elif point == I_Q_REF:
            d_iq += value
        else:
            d_uq += value
    return d_theta, d_omega, d_iq, d_uq


def flatten(rows: Sequence[Sequence[float]]) -> list[float]:
    """The component rows as the flat floats :func:`stimulus_at` reads.

    Raises
    ------
    ValueError
        A row that is not :data:`ROW` floats, or a chirp that does not sweep between
        positive frequencies over a finite window.
    """
    flat: list[float] = []
    for row in rows:
        if len(row) != ROW:
            raise ValueError(f"a stimulus component has {ROW} fields, got {len(row)}")
        kind, f0, f1, t0, t1 = row[1], row[3], row[4], row[6], row[7]
        if kind in (LIN_CHIRP, LOG_CHIRP) and not (f0 > 0.0 and f1 > 0.0
                                                   and math.isfinite(t1) and t1 > t0):
            raise ValueError("a chirp needs f0, f1 > 0 and a finite window")
        if kind == SINE and not f0 > 0.0:
            raise ValueError(f"a sine needs f0 > 0, got {f0!r}")
        flat.extend(float(v) for v in row)
    return flat
