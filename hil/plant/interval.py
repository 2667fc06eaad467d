"""The interval solution: the plant over one constant-voltage interval as a power series.

Over a switching interval the inverter holds a constant alpha-beta voltage. With it every
right-hand side of the model (:mod:`hil.plant.pmsm`) is a polynomial in the state and in
``c, s = cos, sin`` of the electrical angle (``dc/dt = -p omega s``, ``ds/dt = p omega c``),
so the solution's Taylor coefficients around the interval's start follow exactly from a
recurrence (Cauchy products, no derivative evaluated numerically). In the interval's
normalised time ``tau = (t - t0) / h``::

    x_{k+1} = h / (k + 1) * [rhs(x)]_k

The electrical, mechanical and angle equations are solved together: the speed and the
angle vary inside the interval exactly as the series says (the ramps' acceleration, the
load's slope), not frozen. The series is summed until two successive orders fall below
``EPS_SERIES`` of the state's scale (double precision; ~6-9 orders at the paper's
25 µs, p * omega * h = 0.025 at 200 rad/s), so its truncation error is below the
rounding of the sum: the interval's solution is exact to double precision, whatever the
speed's variation. It is evaluated (Horner) at every instant the RK4 integrator stops
at: the 5 µs samples, load changes, ``h_max`` from the piece's start and the interval's
end; a load change starts a new series (the load is a line on each piece).

It does not apply, and :func:`advance` takes the RK4 integrator (:func:`advance_rk4`,
event location through the power stage's :func:`hil.plant.stage.advance_stage`)
instead, counted in ``N_INTEG``:

* ``[plant] integrator = "rk4"`` (``n[INTEGRATOR]`` = 0);
* the DC-link model is on (``n[DCL]``: the link's voltage is a state that moves);
* a trip latches at a checkpoint inside the interval: the interval is integrated again
  from its start by RK4, which latches where it always did;
* the series does not converge within ``SERIES_ORDER`` orders (an interval far longer
  than the machine's time scales) or overflows.

Diode conduction and open phases never reach this module: the emulator sends any leg
that is off or open to :func:`hil.plant.stage.advance_stage` (RK4 with event location).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from firmware_model.jit import kernel
from hil.plant import layout as lay
from hil.plant.exponential import advance_exponential
from hil.plant.pmsm import (
    advance_rk4,
    angle_cos_sin,
    latch,
    load_piece,
    next_load_change,
    record_sample,
    trip_cause,
)

if TYPE_CHECKING:
    from firmware_model.jit import FloatBuffer, IntBuffer

_EPS_T = 1e-12
"""Two instants closer than this (s) are the same instant (as :mod:`hil.plant.pmsm`)."""
EPS_SERIES = 1e-13
"""A series is summed until an order falls below this fraction of the scale of its
quantity and below the order before it (the terms left out shrink by ``~p omega h / k``
per order). 1e-13 is ~1000 units of rounding: over the issue's 20 ms windows the error
stays at the rounding floor (0.8e-12 and 1.7e-12 A; the unit roundoff 2^-53 takes one
order more for 0.7e-12 and 1.6e-12 A, 1e-11 one order less for 2.7e-11 A)."""
_RECIPROCAL = tuple(1.0 / (k + 1.0) for k in range(lay.SERIES_ORDER))
"""1 / (k + 1): a table, not a division per order."""
_M = lay.SERIES_ORDER + 1
_D = lay.SERIES
_Q = _D + _M
_W = _Q + _M
_TH = _W + _M
_C = _TH + _M
_S = _C + _M


@kernel
def expand(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, u_alpha: float, u_beta: float, i_d: float, i_q: float, w: float,
    th: float, t_load: float, slope: float, h: float,
) -> int:
    """Taylor coefficients (in ``tau``) of i_d, i_q, omega, theta, cos and sin of the
    electrical angle over ``h`` (s) from the given state, under constant u_alpha, u_beta
    (V) and the load ``t_load + slope * (t - t0)``; into ``f[SERIES:]``.

    Returns the highest order kept, or -1 when the series did not converge within
    ``SERIES_ORDER`` orders (or overflowed).
    """
    r_s = f[lay.R_S]
    l_d = f[lay.L_D]
    l_q = f[lay.L_Q]
    psi = f[lay.PSI_P]
    p = f[lay.POLES]
    b = f[lay.B_VISC]
    salient = l_d != l_q
    kt15 = 1.5 * p
    dl = l_d - l_q
    hd = h / l_d
    hq = h / l_q
    hj = h / f[lay.J_ROTOR]
    hp = h * p
    pl_q = p * l_q
    pl_d = p * l_d
    p_psi = p * psi
    b_d = _D  # locals: a plain-Python run reads them faster than globals
    b_q = _Q
    b_w = _W
    b_c = _C
    b_s = _S
    f[b_d] = i_d
    f[b_q] = i_q
    f[b_w] = w
    f[_TH] = th
    f[b_c], f[b_s] = angle_cos_sin(f, th)
    eps = EPS_SERIES
    inv_z = 1.0 / eps
    inv_i = 0.0
    inv_w = 0.0
    last = math.inf
    for k in range(lay.SERIES_ORDER):
        wq = 0.0
        wd = 0.0
        ws = 0.0
        wc = 0.0
        for i in range(k + 1):
            wi = f[b_w + i]
            j = k - i
            wq += wi * f[b_q + j]
            wd += wi * f[b_d + j]
            ws += wi * f[b_s + j]
            wc += wi * f[b_c + j]
        dq = 0.0
        if salient:
            for i in range(k + 1):
                dq += f[b_d + i] * f[b_q + k - i]
        ck = f[b_c + k]
        sk = f[b_s + k]
        u_d = u_alpha * ck + u_beta * sk
        u_q = -u_alpha * sk + u_beta * ck
        if k == 0:
            load_k = t_load
        elif k == 1:
            load_k = slope * h
        else:
            load_k = 0.0
        g = _RECIPROCAL[k]
        wk = f[b_w + k]
        qk = f[b_q + k]
        d1 = (hd * g) * (u_d - r_s * f[b_d + k] + pl_q * wq)
        q1 = (hq * g) * (u_q - r_s * qk - pl_d * wd - p_psi * wk)
        w1 = (hj * g) * (kt15 * (psi * qk + dl * dq) - b * wk - load_k)
        c1 = -(hp * g) * ws
        s1 = (hp * g) * wc
        f[b_d + k + 1] = d1
        f[b_q + k + 1] = q1
        f[b_w + k + 1] = w1
        f[_TH + k + 1] = (h * g) * wk
        f[b_c + k + 1] = c1
        f[b_s + k + 1] = s1
        size_i = abs(d1) + abs(q1)
        size_w = abs(w1)
        if not size_i + size_w < math.inf:  # overflow or nan: not this interval
            return -1
        if k == 0:  # the scales: the state and its change over the interval
            scale_i = abs(i_d) + abs(i_q) + size_i
            # the speed: its value, its change, and what the current's scale can move it
            scale_w = abs(w) + size_w + hj * kt15 * psi * scale_i
            # reciprocals of the tolerances (0: a quantity that does not move here)
            inv_i = 1.0 / (eps * scale_i) if scale_i > 0.0 else 0.0
            inv_w = 1.0 / (eps * scale_w) if scale_w > 0.0 else 0.0
        size = max(size_i * inv_i, size_w * inv_w, (abs(c1) + abs(s1)) * inv_z)
        if size <= 1.0 and size <= last:
            return k + 1
        last = size
    return -1


@kernel
def state_at(f: FloatBuffer, order: int, tau: float) -> tuple[float, float, float, float]:
    """i_d, i_q, omega, theta of the series in ``f[SERIES:]`` (up to ``order``) at ``tau``
    (Horner)."""
    b_d = _D
    b_q = _Q
    b_w = _W
    b_th = _TH
    x_d: float = f[b_d + order]
    x_q: float = f[b_q + order]
    x_w: float = f[b_w + order]
    x_th: float = f[b_th + order]
    for k in range(order - 1, -1, -1):
        x_d = x_d * tau + f[b_d + k]
        x_q = x_q * tau + f[b_q + k]
        x_w = x_w * tau + f[b_w + k]
        x_th = x_th * tau + f[b_th + k]
    return x_d, x_q, x_w, x_th


@kernel
def advance_interval(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, n: IntBuffer, samples: FloatBuffer, u_alpha: float, u_beta: float,
    t_end: float,
) -> bool:
    """Advance to ``t_end`` (s) under constant u_alpha, u_beta (V) by the interval
    solution, recording the samples and checking the trips at the instants
    :func:`advance_rk4` would; False (state and samples as before) where it does not
    apply: a trip inside the interval, a series that does not converge."""
    t = f[lay.T]
    i_d, i_q, w, th = f[lay.I_D], f[lay.I_Q], f[lay.OMEGA], f[lay.THETA]
    t_start, d_start, q_start, w_start, th_start = t, i_d, i_q, w, th
    samples_start = n[lay.SAMPLES]
    sample_dt = f[lay.SAMPLE_DT]
    h_max = f[lay.H_MAX]
    next_sample_t = n[lay.SAMPLES] * sample_dt
    latched = n[lay.LATCH] != 0
    i_trip2 = math.inf if latched else f[lay.I_TRIP] * f[lay.I_TRIP]
    w_trip = math.inf if latched else f[lay.OMEGA_TRIP]
    failed = False
    while t < t_end - _EPS_T and not failed:
        next_change = next_load_change(f, n, t)
        t_piece = min(t_end, next_change)
        h = t_piece - t
        t_load, slope = load_piece(f, n, t)
        order = expand(f, u_alpha, u_beta, i_d, i_q, w, th, t_load, slope, h)
        if order < 0:
            failed = True
            break
        t0 = t
        inv_h = 1.0 / h
        while t < t_piece - _EPS_T:
            t_next = min(t_piece, next_sample_t, t + h_max)
            tau = 1.0 if t_next == t_piece else (t_next - t0) * inv_h
            i_d, i_q, w, th = state_at(f, order, tau)
            t = t_next
            if abs(t - next_sample_t) <= _EPS_T:
                t = next_sample_t
                f[lay.T] = t
                f[lay.I_D] = i_d
                f[lay.I_Q] = i_q
                f[lay.OMEGA] = w
                f[lay.THETA] = th
                record_sample(f, n, samples)
                next_sample_t = n[lay.SAMPLES] * sample_dt
            if i_d * i_d + i_q * i_q > i_trip2 or abs(w) > w_trip:
                cause = trip_cause(f, i_d, i_q, w, th)
                if cause != 0:
                    if t < t_end - _EPS_T:  # inside: RK4 from the interval's start
                        failed = True
                        break
                    latch(f, n, cause, t)
        if abs(t - next_change) <= _EPS_T:
            t = next_change
    if failed:
        f[lay.T] = t_start
        f[lay.I_D] = d_start
        f[lay.I_Q] = q_start
        f[lay.OMEGA] = w_start
        f[lay.THETA] = th_start
        n[lay.SAMPLES] = samples_start
        return False
    if abs(t - t_end) <= _EPS_T:
        t = t_end
    f[lay.T] = t
    f[lay.I_D] = i_d
    f[lay.I_Q] = i_q
    f[lay.OMEGA] = w
    f[lay.THETA] = th
    return True


@kernel
def advance(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, n: IntBuffer, samples: FloatBuffer, u_alpha: float, u_beta: float,
    t_end: float,
) -> None:
    """Advance the three-phase plant to ``t_end`` (s) under constant u_alpha, u_beta (V):
    for L_d = L_q the round-rotor closed form
    (:func:`hil.plant.exponential.advance_exponential`) where it applies, else the series
    here (both counted in ``n[N_CLOSED]``), else RK4 (:func:`advance_rk4`, counted in
    ``n[N_INTEG]``); see the module docstring."""
    if n[lay.INTEGRATOR] != 0 and n[lay.DCL] == 0 and (
            (f[lay.L_D] == f[lay.L_Q]
             and advance_exponential(f, n, samples, u_alpha, u_beta, t_end))
            or advance_interval(f, n, samples, u_alpha, u_beta, t_end)):
        n[lay.N_CLOSED] += 1
        return
    n[lay.N_INTEG] += 1
    advance_rk4(f, n, samples, u_alpha, u_beta, t_end)
