"""The closed-form interval for a round-rotor motor (L_d = L_q): exponentials, not a series.

In the stationary frame with the stator flux ``lambda = L i + psi e^{j phi}`` (complex
alpha-beta, ``phi = p theta``, ``a = r_s / L``) the electrical model is exactly::

    d lambda / dt = u - a lambda + a psi e^{j phi(t)}

With the speed frozen at the interval's start (``w = p omega0``) the solution is three
exponentials; in the rotor frame of each instant ``t`` (``E = e^{-a t}``,
``S = e^{-j w t}``, ``C = a psi / (a + j w)``)::

    Lambda_f(t) = (Lambda_0 - C) E S + (u'/a) (1 - E) S + C,   i_dq = (Lambda - psi) / L

On the uniform 5 µs sample grid ``E`` and ``S`` are powers of one factor each, so every
sample is a few complex multiply-adds (no exp, cos or sin per sample). The speed is not
frozen: the angle's deviation from the frozen line, ``eta(t) = phi - phi0 - w t``, is taken
as its Taylor polynomial from the derivatives at the start (``alpha``, ``alpha'``,
``alpha''``: ``eta`` to order t^4, its first neglected term ~ p alpha''' t^5 / 120, 5e-12
rad at 25 µs on the paper motor), which rotates the frozen flux by ``e^{-j eta}``, and its
first-order effect on the flux, ``j a psi int e^{-(a + j w)(t - s)} eta(s) ds`` (to second
order in ``(a + j w) t`` = 0.025), is added in closed form. The mechanics then integrates
the torque of those samples exactly for a polynomial of degree M (closed Newton-Cotes on the
M + 1 samples: ``omega`` and ``theta`` at the interval's end, the state carried on), and
the interior samples' speed and angle are the Taylor polynomials corrected by the end's
difference times ``(k / M)^4`` and ``(k / M)^5``.

It applies (:func:`advance_exponential` returns False otherwise, and the series of
:mod:`hil.plant.interval` takes the interval) to an interval of ``M`` = 4..8 whole sample
steps starting on a sample, with no load change inside, ``h_max`` at least a sample step,
``|p omega| h <= 0.1`` and no trip at any of its samples.
"""

from __future__ import annotations

import math
from fractions import Fraction
from typing import TYPE_CHECKING

from firmware_model.jit import float_buffer, kernel
from hil.plant import layout as lay
from hil.plant.pmsm import angle_cos_sin, load_at, load_scan

if TYPE_CHECKING:
    from firmware_model.jit import FloatBuffer, IntBuffer

_EPS_T = 1e-12
M_MIN, M_MAX = 4, 8
"""Sample steps per interval the closed form takes (fewer: the series)."""
WH_MAX = 0.1
REFRESH = 64
"""The end's cos, sin of the angle are the start's turned (no libm call), except every
REFRESH-th control period, where the sensors compute them afresh: the turned pair's
rounding (~1e-16 per interval) cannot pile up."""
"""Largest |p omega| * h (rad) the closed form takes (4x the paper cycle's top speed)."""


def _weights(m: int) -> tuple[list[float], list[float]]:
    """Closed Newton-Cotes weights on nodes 0..m (unit step): int_0^m f and
    int_0^m (m - s) f(s) ds of the degree-m interpolant, exactly (rational)."""
    single, double = [], []
    for j in range(m + 1):
        # the Lagrange basis polynomial of node j, coefficients in ascending powers
        coef = [Fraction(1)]
        for i in range(m + 1):
            if i == j:
                continue
            den = Fraction(j - i)
            coef = [(c_lo - i * c) / den for c, c_lo in zip([*coef, Fraction(0)],
                                                              [Fraction(0), *coef], strict=True)]
        single.append(float(sum(c * Fraction(m) ** (k + 1) / (k + 1)
                                for k, c in enumerate(coef))))
        double.append(float(sum(c * Fraction(m) ** (k + 2) / ((k + 1) * (k + 2))
                                for k, c in enumerate(coef))))
    return single, double


def _tables() -> tuple[tuple[float, ...], tuple[float, ...]]:
    single: list[float] = []
    double: list[float] = []
    for m in range(M_MAX + 1):
        w, v = _weights(m) if m >= M_MIN else ([0.0] * (m + 1), [0.0] * (m + 1))
        single += w
        double += v
    return tuple(single), tuple(double)


_W_TABLE, _V_TABLE = _tables()
_W = float_buffer(_W_TABLE)
_V = float_buffer(_V_TABLE)
"""Flat tables: the weights of M start at index M (M + 1) / 2. Compiled, a global array is
a constant of the kernel: indexing it is one load (a global tuple indexed at run time
compiles to a jump table, two indirect branches per sample)."""


@kernel
def advance_exponential(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, n: IntBuffer, samples: FloatBuffer, u_alpha: float, u_beta: float,
    t_end: float,
) -> bool:
    """Advance to ``t_end`` (s) under constant u_alpha, u_beta (V) by the closed form,
    recording the samples; False (nothing changed) where it does not apply."""
    t0 = f[lay.T]
    dt = f[lay.SAMPLE_DT]
    first = n[lay.SAMPLES]
    if abs((first - 1) * dt - t0) > _EPS_T or f[lay.H_MAX] < dt - _EPS_T:
        return False
    m = int((t_end - t0) / dt + 0.5)
    if m < M_MIN or m > M_MAX or abs((first - 1 + m) * dt - t_end) > _EPS_T:
        return False
    # one scan of the profile: the start's load, its piece's slope, the next breakpoints
    t_load, piece_slope, after, change = load_scan(f, n, t0)
    if change < t_end - _EPS_T:
        return False
    r_s = f[lay.R_S]
    ell = f[lay.L_D]
    psi = f[lay.PSI_P]
    p = f[lay.POLES]
    jr = f[lay.J_ROTOR]
    b = f[lay.B_VISC]
    i_d, i_q, w0, th0 = f[lay.I_D], f[lay.I_Q], f[lay.OMEGA], f[lay.THETA]
    w = p * w0
    x = w * dt
    if abs(x) * m > WH_MAX:
        return False
    c0, s0 = angle_cos_sin(f, th0)
    u_d = u_alpha * c0 + u_beta * s0
    u_q = -u_alpha * s0 + u_beta * c0
    slope = 0.0
    if n[lay.LOAD_RAMPS] != 0:
        slope = load_at(f, n, t0 + dt) - t_load  # per sample step (a line on the piece)
        slope /= dt
    inv_ell = 1.0 / ell
    inv_j = 1.0 / jr
    a = r_s * inv_ell
    kt = 1.5 * p * psi
    # derivatives at the start (rotor frame): the angle's deviation from the frozen line
    did = (u_d - r_s * i_d + w * ell * i_q) * inv_ell
    diq = (u_q - r_s * i_q - w * (ell * i_d + psi)) * inv_ell
    al0 = (kt * i_q - b * w0 - t_load) * inv_j
    al1 = (kt * diq - b * al0 - slope) * inv_j
    d2iq = (-w * u_d - r_s * diq - p * al0 * (ell * i_d + psi) - w * ell * did) * inv_ell
    al2 = (kt * d2iq - b * al1) * inv_j
    e2 = p * al0 * (dt * dt) * 0.5
    e3 = p * al1 * (dt * dt * dt) * (1.0 / 6.0)
    e4 = p * al2 * (dt * dt * dt * dt) * (1.0 / 24.0)
    # e^{-j x} by its Taylor polynomial (|x| <= 0.1 / 4: the first term left out < 1e-19)
    x2 = x * x
    cr = 1.0 - x2 * (0.5 - x2 * (1.0 / 24.0 - x2 * (1.0 / 720.0 - x2 * (1.0 / 40320.0))))
    sr = -x * (1.0 - x2 * (1.0 / 6.0 - x2 * (1.0 / 120.0 - x2 * (1.0 / 5040.0
                                                            - x2 * (1.0 / 362880.0)))))
    x_a = a * dt
    if f[lay.EXP] == x_a:  # the same motor and grid as the last interval
        e1 = f[lay.EXP + 1]
        d1 = f[lay.EXP + 2]
    else:
        e1 = math.exp(-x_a)
        d1 = -math.expm1(-x_a)
        f[lay.EXP] = x_a
        f[lay.EXP + 1] = e1
        f[lay.EXP + 2] = d1
    apsi_den = a * psi / (a * a + w * w)
    cc_re = apsi_den * a
    cc_im = -apsi_den * w
    l0_re = ell * i_d + psi - cc_re
    l0_im = ell * i_q - cc_im
    inv_a = ell / r_s
    ua_re = u_d * inv_a
    ua_im = u_q * inv_a
    apd = a * psi * dt
    cd_re = a * dt
    cd_im = w * dt
    c2_re = cd_re * cd_re - cd_im * cd_im
    c2_im = 2.0 * cd_re * cd_im
    base_w = m * (m + 1) // 2
    f1, f2, f3 = e2 * (1.0 / 3.0), e3 * 0.25, e4 * 0.2
    g1, g2 = e2 * (1.0 / 12.0), e3 * 0.05
    h1 = e2 * (1.0 / 60.0)
    inv_l = 1.0 / ell
    inv_p = 1.0 / p
    a6 = al2 * (1.0 / 6.0)
    b1 = 0.5 * al1
    # the samples: frozen flux, rotated by eta, plus its flux correction
    ek = 1.0
    dk = 0.0
    sk_re = 1.0
    sk_im = 0.0
    acc_w = _W[base_w] * (kt * i_q - b * w0 - t_load)
    acc_v = _V[base_w] * (kt * i_q - b * w0 - t_load)
    lim = n[lay.LATCH] == 0
    i_trip2 = f[lay.I_TRIP] * f[lay.I_TRIP]
    w_trip = f[lay.OMEGA_TRIP]
    j0 = (first - n[lay.SAMPLE_BASE]) * lay.SAMPLE_WIDTH
    last_d = 0.0
    last_q = 0.0
    eta_m = 0.0
    phi_re = 0.0
    phi_im = 0.0
    dl_re = 0.0
    dl_im = 0.0
    for k in range(1, m + 1):
        dk = dk + ek * d1
        ek = ek * e1
        sk_re, sk_im = sk_re * cr - sk_im * sr, sk_re * sr + sk_im * cr
        es_re = ek * sk_re
        es_im = ek * sk_im
        phi_re = l0_re * es_re - l0_im * es_im + dk * (ua_re * sk_re - ua_im * sk_im) + cc_re
        phi_im = l0_re * es_im + l0_im * es_re + dk * (ua_re * sk_im + ua_im * sk_re) + cc_im
        fk = float(k)
        eta = fk * fk * (e2 + fk * (e3 + fk * e4))
        k3 = fk * fk * fk
        i1 = k3 * (f1 + fk * (f2 + fk * f3))
        i2 = k3 * fk * (g1 + fk * g2)
        i3 = k3 * fk * fk * h1
        # j a psi dt (i1 - c dt i2 + (c dt)^2 i3)
        q_re = i1 - cd_re * i2 + c2_re * i3
        q_im = -cd_im * i2 + c2_im * i3
        dl_re = -apd * q_im
        dl_im = apd * q_re
        ce = 1.0 - 0.5 * eta * eta
        last_d = (phi_re * ce + phi_im * eta + dl_re - psi) * inv_l
        last_q = (phi_im * ce - phi_re * eta + dl_im) * inv_l
        tk = fk * dt
        wt = w0 + tk * (al0 + tk * (b1 + tk * a6))
        if lim and (last_d * last_d + last_q * last_q > i_trip2 or abs(wt) > w_trip):
            return False
        g = kt * last_q - b * wt - t_load - slope * tk
        acc_w += _W[base_w + k] * g
        acc_v += _V[base_w + k] * g
        eta_m = eta
        j = j0 + (k - 1) * lay.SAMPLE_WIDTH
        samples[j + 1] = last_d
        samples[j + 2] = last_q
        samples[j + 3] = wt
        samples[j + 4] = th0 + w0 * tk + eta * inv_p
    h = m * dt
    w_end = w0 + dt * inv_j * acc_w
    th_end = th0 + w0 * h + dt * dt * inv_j * acc_v
    if lim and abs(w_end) > w_trip:
        return False
    dw = w_end - samples[j0 + (m - 1) * lay.SAMPLE_WIDTH + 3]
    dth = th_end - samples[j0 + (m - 1) * lay.SAMPLE_WIDTH + 4]
    # the end's current on the end's angle (the Taylor angle differs by p * dth)
    eta_e = eta_m + p * dth
    ce = 1.0 - 0.5 * eta_e * eta_e
    last_d = (phi_re * ce + phi_im * eta_e + dl_re - psi) * inv_l
    last_q = (phi_im * ce - phi_re * eta_e + dl_im) * inv_l
    inv_m = 1.0 / m
    t_last = (first - 1 + m) * dt
    # the end's load: the start's on a flat piece with no breakpoint up to the end (the
    # same IEEE value load_at gives there), else evaluated
    load_end = (t_load if after > t_last and piece_slope == 0.0
                else load_at(f, n, t_last))
    for k in range(1, m + 1):
        j = j0 + (k - 1) * lay.SAMPLE_WIDTH
        r = k * inv_m
        r4 = r * r * r * r
        t = (first + k - 1) * dt
        samples[j] = t
        samples[j + 3] += dw * r4
        samples[j + 4] += dth * r4 * r
        # the end sample on a load breakpoint takes the new value, as record_sample does
        if slope != 0.0:
            samples[j + 5] = load_at(f, n, t)
        else:
            samples[j + 5] = t_load if k < m else load_end
    je = j0 + (m - 1) * lay.SAMPLE_WIDTH
    samples[je + 1] = last_d
    samples[je + 2] = last_q
    samples[je + 3] = w_end
    samples[je + 4] = th_end
    if n[lay.K] & (REFRESH - 1) != 0:
        # the end's cos, sin: the start's turned by w h + eta (the sensors read them)
        ez = eta_e - eta_e * eta_e * eta_e * (1.0 / 6.0)
        r_re = sk_re * ce + sk_im * ez
        r_im = sk_re * ez - sk_im * ce
        f[lay.ANGLE] = th_end
        f[lay.ANGLE + 1] = c0 * r_re - s0 * r_im
        f[lay.ANGLE + 2] = c0 * r_im + s0 * r_re
    n[lay.SAMPLES] = first + m
    f[lay.T] = t_end
    f[lay.I_D] = last_d
    f[lay.I_Q] = last_q
    f[lay.OMEGA] = w_end
    f[lay.THETA] = th_end
    return True
