"""PMSM dq model integrated under a piecewise-constant alpha-beta inverter voltage.

The inverter holds its alpha-beta voltage over each interval, so the dq voltage
rotates with the rotor inside the interval (unlike gym-electric-motor, which
freezes u_dq per step). The model (docs/design/spec.md §1, physical signs)::

    L_d di_d/dt = u_d - r_s i_d + p omega L_q i_q
    L_q di_q/dt = u_q - r_s i_q - p omega L_d i_d - p omega psi_p
    J   domega/dt = 1.5 p (psi_p i_q + (L_d - L_q) i_d i_q) - b_visc omega - t_load
        dtheta/dt = omega

is advanced (by :class:`hil.plant.motor.PmsmPlant`) over each interval by the interval
solution of :mod:`hil.plant.interval` where it applies, else (and always with
``integrator = Integrator.RK4``) integrated by
:func:`advance_rk4`: classic RK4 on sub-steps of at most ``h_max`` (default 5 µs; within
~1e-6 A of a 0.1 µs RK4 over 20 ms at 200 rad/s, tests/plant/test_interval.py), which stop
exactly at every sample instant, every load-torque change and every inverter switching
instant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from firmware_model.jit import as_array, kernel
from hil.plant import layout as lay
from hil.plant.params import LatchCause

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from firmware_model.jit import FloatBuffer, IntBuffer

_EPS_T = 1e-12
"""Two instants closer than this (s) are the same instant."""
SQRT3 = math.sqrt(3.0)
OVER_CURRENT = int(LatchCause.OVER_CURRENT)
OVER_SPEED = int(LatchCause.OVER_SPEED)

@dataclass(frozen=True, slots=True)
class PlantState:
    """True plant state: t (s), i_d, i_q (A), omega (rad/s, mech), theta (rad, mech,
    multi-turn), t_load (N*m)."""

    t: float
    i_d: float
    i_q: float
    omega: float
    theta: float
    t_load: float


class SampleLog:
    """True states sampled on a fixed grid (every ``sample_dt``): one column per field.

    Columns are lists or float64 arrays (a plant hands out read-only array views).
    """

    __slots__ = ("i_d", "i_q", "omega", "t", "t_load", "theta")

    def __init__(self) -> None:
        self.t: list[float] | NDArray[np.float64] = []
        self.i_d: list[float] | NDArray[np.float64] = []
        self.i_q: list[float] | NDArray[np.float64] = []
        self.omega: list[float] | NDArray[np.float64] = []
        self.theta: list[float] | NDArray[np.float64] = []
        self.t_load: list[float] | NDArray[np.float64] = []


def table_columns(buffer: FloatBuffer, rows: int, width: int) -> NDArray[np.float64]:
    """The first ``rows`` rows of a flat row-major table as a read-only (rows, width) array."""
    table = as_array(buffer[: rows * width]).reshape(rows, width)
    table.flags.writeable = False
    return table


@kernel
def load_between(f: FloatBuffer, n: IntBuffer, t: float, tau: float) -> float:
    """Load torque (N*m) at ``tau`` on the profile's piece that holds at ``t``
    (:meth:`LoadProfile.breakpoints` over the flat buffer: ``(time, torque, slope)``
    triples); ``tau = t`` is :meth:`LoadProfile.at`."""
    value: float = f[lay.T_LOAD0]
    for i in range(n[lay.N_LOADS]):
        j = lay.LOAD + 3 * i
        start: float = f[j]
        if t >= start:
            value = f[j + 1] + f[j + 2] * (tau - start)
        else:
            break
    extra: float = f[lay.T_EXTRA]
    if extra != 0.0:  # a load impulse (hil.plant.faults)
        value += extra
    return value


@kernel
def load_piece(f: FloatBuffer, n: IntBuffer, t: float) -> tuple[float, float]:
    """The load at ``t`` (N*m) and the slope (N*m/s) of the profile's piece that holds
    there: ``load_between(f, n, t, t + x)`` is the value plus slope times x."""
    value: float = f[lay.T_LOAD0]
    slope: float = 0.0
    for i in range(n[lay.N_LOADS]):
        j = lay.LOAD + 3 * i
        start: float = f[j]
        if t >= start:
            value = f[j + 1] + f[j + 2] * (t - start)
            slope = f[j + 2]
        else:
            break
    extra: float = f[lay.T_EXTRA]
    if extra != 0.0:  # a load impulse (hil.plant.faults)
        value += extra
    return value, slope


@kernel
def load_at(f: FloatBuffer, n: IntBuffer, t: float) -> float:
    """Load torque at ``t`` (N*m): :meth:`LoadProfile.at` over the flat buffer."""
    return load_between(f, n, t, t)


@kernel
def load_scan(f: FloatBuffer, n: IntBuffer, t: float) -> tuple[float, float, float, float]:
    """One scan of the load profile at ``t`` (s): the load there (:func:`load_at`, N*m),
    the slope of its piece (N*m/s), the first breakpoint after ``t`` and the first after
    ``t + _EPS_T`` (:func:`next_load_change`); +inf where there is none."""
    value: float = f[lay.T_LOAD0]
    slope: float = 0.0
    after = math.inf
    change = math.inf
    beyond = False
    for i in range(n[lay.N_LOADS]):
        j = lay.LOAD + 3 * i
        start: float = f[j]
        if not beyond:
            if t >= start:
                value = f[j + 1] + f[j + 2] * (t - start)
                slope = f[j + 2]
            else:
                beyond = True
                after = start
        if start > t + _EPS_T:
            change = start
            break
    extra: float = f[lay.T_EXTRA]
    if extra != 0.0:  # a load impulse (hil.plant.faults)
        value += extra
    return value, slope, after, change


@kernel
def next_load_change(f: FloatBuffer, n: IntBuffer, t: float) -> float:
    """First load breakpoint (a step, a ramp's start or end) after ``t`` (s), +inf if none."""
    for i in range(n[lay.N_LOADS]):
        change: float = f[lay.LOAD + 3 * i]
        if change > t + _EPS_T:
            return change
    return math.inf


@kernel
def record_sample(f: FloatBuffer, n: IntBuffer, samples: FloatBuffer) -> None:
    """Append the current state to the sample table."""
    j = (n[lay.SAMPLES] - n[lay.SAMPLE_BASE]) * lay.SAMPLE_WIDTH
    t = f[lay.T]
    samples[j] = t
    samples[j + 1] = f[lay.I_D]
    samples[j + 2] = f[lay.I_Q]
    samples[j + 3] = f[lay.OMEGA]
    samples[j + 4] = f[lay.THETA]
    samples[j + 5] = load_at(f, n, t)
    n[lay.SAMPLES] += 1


@kernel
def angle_cos_sin(f: FloatBuffer, th: float) -> tuple[float, float]:
    """``cos, sin`` of the electrical angle ``f[POLES] * th`` (``th`` in rad, mechanical).

    The last pair is kept in ``f[ANGLE:ANGLE + 3]``: a step computes it once for the state
    its row logs, its interval starts from and its sensors read, not three times. The
    values are the same IEEE results either way (``th = 0`` is not cached: its sine's
    sign of zero follows the argument's).
    """
    if th == f[lay.ANGLE] and th != 0.0:
        return f[lay.ANGLE + 1], f[lay.ANGLE + 2]
    th_el = f[lay.POLES] * th
    c = math.cos(th_el)
    s = math.sin(th_el)
    f[lay.ANGLE] = th
    f[lay.ANGLE + 1] = c
    f[lay.ANGLE + 2] = s
    return c, s


@kernel
def phase_currents_cs(i_d: float, i_q: float, c: float, s: float) -> tuple[float, float, float]:
    """Phase currents (A) of the dq currents at an electrical angle of cosine ``c``, sine
    ``s``."""
    i_alpha = i_d * c - i_q * s
    i_beta = i_d * s + i_q * c
    i_b = -0.5 * i_alpha + 0.5 * SQRT3 * i_beta
    return i_alpha, i_b, -i_alpha - i_b


@kernel
def phase_currents_dq(i_d: float, i_q: float, th_el: float) -> tuple[float, float, float]:
    """Phase currents (A) of the dq currents at electrical angle ``th_el``."""
    c, s = math.cos(th_el), math.sin(th_el)
    i_alpha = i_d * c - i_q * s
    i_beta = i_d * s + i_q * c
    i_b = -0.5 * i_alpha + 0.5 * SQRT3 * i_beta
    return i_alpha, i_b, -i_alpha - i_b


@kernel
def trip_cause(f: FloatBuffer, i_d: float, i_q: float, w: float, th: float) -> int:
    """The hardware trips (LatchCause bits) the state exceeds, 0 if none."""
    cause = 0
    i_trip = f[lay.I_TRIP]
    if i_d * i_d + i_q * i_q > i_trip * i_trip:  # |i_dq| bounds every phase current
        i_a, i_b, i_c = phase_currents_dq(i_d, i_q, f[lay.POLES] * th)
        if max(abs(i_a), abs(i_b), abs(i_c)) > i_trip:
            cause |= OVER_CURRENT
    if abs(w) > f[lay.OMEGA_TRIP]:
        cause |= OVER_SPEED
    return cause


@kernel
def trip_check(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, n: IntBuffer, i_d: float, i_q: float, w: float, th: float,
    t: float,
) -> bool:
    """Latch over-current / over-speed when exceeded (not yet latched); True if it tripped."""
    if n[lay.LATCH] != 0:
        return False
    cause = trip_cause(f, i_d, i_q, w, th)
    if cause == 0:
        return False
    latch(f, n, cause, t)
    return True


@kernel
def latch(f: FloatBuffer, n: IntBuffer, cause: int, t: float) -> None:
    """Latch the safe state for ``cause`` (LatchCause bits) at time ``t`` (s)."""
    if n[lay.LATCH] == 0:
        f[lay.TRIP_T] = t
        n[lay.TRIP_K] = n[lay.K]
    n[lay.LATCH] |= cause


@kernel
def advance_rk4(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, n: IntBuffer, samples: FloatBuffer, u_alpha: float, u_beta: float,
    t_end: float,
) -> None:
    """Integrate the state in ``f`` to ``t_end`` (s) under constant u_alpha, u_beta (V).

    RK4 on sub-steps of at most ``f[H_MAX]`` that stop at every sample instant and
    every load change; samples are appended to ``samples`` (room for
    ``(t_end - t) / sample_dt + 2`` of them must be there). After every sub-step the
    hardware trips are checked (:func:`trip_check`, unless already latched): when one
    latches the integration stops there (``f[T]`` < ``t_end``) so the caller can apply
    the safe state for the rest of the interval.
    """
    r_s = f[lay.R_S]
    l_d = f[lay.L_D]
    l_q = f[lay.L_Q]
    psi = f[lay.PSI_P]
    p = f[lay.POLES]
    j = f[lay.J_ROTOR]
    b = f[lay.B_VISC]
    h_max = f[lay.H_MAX]
    sample_dt = f[lay.SAMPLE_DT]
    kt15 = 1.5 * p
    dl = l_d - l_q
    inv_ld, inv_lq, inv_j = 1.0 / l_d, 1.0 / l_q, 1.0 / j
    t = f[lay.T]
    i_d, i_q, w, th = f[lay.I_D], f[lay.I_Q], f[lay.OMEGA], f[lay.THETA]
    next_sample_t = n[lay.SAMPLES] * sample_dt
    next_change = next_load_change(f, n, t)
    t_load = load_at(f, n, t)
    ramping = n[lay.LOAD_RAMPS] != 0
    cos, sin = math.cos, math.sin
    latched = n[lay.LATCH] != 0
    i_trip2 = math.inf if latched else f[lay.I_TRIP] * f[lay.I_TRIP]
    w_trip = math.inf if latched else f[lay.OMEGA_TRIP]
    tripped = False

    def deriv(i_d: float, i_q: float, w: float, th: float,
              t_load: float) -> tuple[float, float, float]:
        c = cos(p * th)
        s = sin(p * th)
        u_d = u_alpha * c + u_beta * s
        u_q = -u_alpha * s + u_beta * c
        pw = p * w
        did = (u_d - r_s * i_d + pw * l_q * i_q) * inv_ld
        diq = (u_q - r_s * i_q - pw * (l_d * i_d + psi)) * inv_lq
        dw = (kt15 * (psi * i_q + dl * i_d * i_q) - b * w - t_load) * inv_j
        return did, diq, dw

    while t < t_end - _EPS_T:
        t_next = min(t_end, next_sample_t, next_change, t + h_max)
        h = t_next - t
        if ramping:  # a ramp: its value at the sub-step's midpoint (exact for a line)
            t_load = load_between(f, n, t, t + 0.5 * h)
        a1, b1, c1 = deriv(i_d, i_q, w, th, t_load)
        h2 = 0.5 * h
        a2, b2, c2 = deriv(i_d + h2 * a1, i_q + h2 * b1, w + h2 * c1, th + h2 * w, t_load)
        w2 = w + h2 * c1
        a3, b3, c3 = deriv(i_d + h2 * a2, i_q + h2 * b2, w + h2 * c2, th + h2 * w2, t_load)
        w3 = w + h2 * c2
        a4, b4, c4 = deriv(i_d + h * a3, i_q + h * b3, w + h * c3, th + h * w3, t_load)
        w4 = w + h * c3
        h6 = h / 6.0
        i_d += h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        i_q += h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        th += h6 * (w + 2.0 * w2 + 2.0 * w3 + w4)
        w += h6 * (c1 + 2.0 * c2 + 2.0 * c3 + c4)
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
        if abs(t - next_change) <= _EPS_T:
            t = next_change
            next_change = next_load_change(f, n, t)
            t_load = load_at(f, n, t)
        if ((i_d * i_d + i_q * i_q > i_trip2 or abs(w) > w_trip)
                and trip_check(f, n, i_d, i_q, w, th, t)):
            tripped = True
            break
    if not tripped and abs(t - t_end) <= _EPS_T:
        t = t_end
    f[lay.T] = t
    f[lay.I_D] = i_d
    f[lay.I_Q] = i_q
    f[lay.OMEGA] = w
    f[lay.THETA] = th
