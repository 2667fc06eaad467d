"""Power stage with switches off: free-wheeling diodes, open phases, event-driven integration.

When every leg of the inverter is switched (upper or lower switch on) the stage is a
voltage source and :func:`hil.plant.interval.advance` advances the motor. This module
integrates the cases where at least one leg is not: a leg whose two switches are off
(``LEG_OFF``: inverter disabled, "freewheel") conducts only through its diodes, a
disconnected leg (``LEG_OPEN``: the ``open_phase`` fault) never conducts.

The circuit's equations (topologies, diode and open-phase physics) are in
:mod:`hil.plant.circuit`.

Every topology is integrated with RK4 on the sub-step grid of the ordinary path
(samples, load changes, ``h_max``); a sub-step across an event (a diode current through
zero, a floating terminal reaching a rail, a line EMF reaching u_dc) is shortened to the
event (Illinois root finding on the step length, to ``_ROOT_T``) and the topology
switches there. At an event a diode current below ``_EPS_I`` is extinguished with it,
and a diode starts conducting at the entry of an interval only with a forward voltage
above ``_TOL_V`` (no chattering at exact ties).

Opening a conducting phase (``LEG_OPEN`` applied under current) removes that phase's
current at once, keeping the line component of the other two (i = (i_x - i_y) / 2): the
magnetic energy of the removed component goes into the breaking arc, which is not
modelled.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from firmware_model.jit import kernel
from hil.plant import layout as lay
from hil.plant.circuit import (
    LEG_HIGH,
    LEG_LOW,
    LEG_OFF,
    LEG_OPEN,
    TOPO_NONE,
    TOPO_THREE,
    leg_voltage,
    open_voltage,
    pair_drive,
    pair_h,
    pair_of,
    pair_rhs,
    phase_currents,
    rk4,
)
from hil.plant.pmsm import (
    load_at,
    load_between,
    next_load_change,
    phase_currents_dq,
    record_sample,
    trip_check,
)

if TYPE_CHECKING:
    from firmware_model.jit import FloatBuffer, IntBuffer

__all__ = ["LEG_HIGH", "LEG_LOW", "LEG_OFF", "LEG_OPEN", "TOPO_NONE", "TOPO_THREE",
           "advance_stage", "phase_currents"]

_EPS_T = 1e-12
"""Two instants closer than this (s) are the same instant (as :mod:`hil.plant.pmsm`)."""
_EPS_I = 1e-9
"""A, a diode current this small at an event is extinguished with it."""
_TOL_V = 1e-9
"""V, forward voltage a diode needs at the start of an interval to start conducting."""
_ROOT_T = 1e-15
"""s, events are located to this."""
_MAX_EVENTS = 100_000
"""Per call; a guard against chattering (never reached by the physics tested)."""


@kernel
def event_value(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, kind: int, topo: int, modes: tuple[int, int, int],
    d: tuple[int, int, int], u_dc: float, i_d: float, i_q: float, ip: float, w: float,
    th: float, t_load: float,
) -> float:
    """Value of event function ``kind`` (> 0: the event has happened).

    ``kind`` 0-2: the diode current of that phase reversed (three phases); 3: the pair
    current reversed; 4: the open phase's terminal rose above u_dc; 5: it fell below 0;
    6 + 2*o + s: from rest, the pair of open phase o starts with a current of sign
    (+1, -1)[s] into its first phase.
    """
    if kind < 3:
        i_abc = phase_currents_dq(i_d, i_q, f[lay.POLES] * th)
        return -d[kind] * i_abc[kind]
    if kind == 3:
        x, _ = pair_of(topo)
        return -d[x] * ip
    if kind < 6:
        x, y = pair_of(topo)
        direction = d[x]
        v_x = leg_voltage(modes[x], direction, u_dc)
        v_y = leg_voltage(modes[y], -direction, u_dc)
        dip, _, _, _ = pair_rhs(f, topo, v_x - v_y, ip, w, th, t_load)
        lam = open_voltage(f, topo, v_x, v_y, ip, dip, w, th)
        return lam - u_dc if kind == 4 else -lam
    o = (kind - 6) // 2
    x, y = pair_of(o)
    if (kind - 6) % 2 == 0:
        return pair_drive(f, modes, x, y, u_dc, w, th)
    return pair_drive(f, modes, y, x, u_dc, w, th)


@kernel
def armed(kind: int, topo: int, modes: tuple[int, int, int], d: tuple[int, int, int]) -> bool:
    """Whether event ``kind`` can happen in topology ``topo`` with these legs."""
    if topo == TOPO_THREE:
        return kind < 3 and modes[kind] == LEG_OFF and d[kind] != 0
    if topo == TOPO_NONE:
        return kind >= 6
    x, y = pair_of(topo)
    if kind == 3:
        return modes[x] == LEG_OFF or modes[y] == LEG_OFF
    if 4 <= kind <= 5:
        return modes[topo] == LEG_OFF
    return False


@kernel
def start_conduction(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, topo: int, modes: tuple[int, int, int], d: tuple[int, int, int],
    u_dc: float, i_d: float, i_q: float, ip: float, w: float, th: float, t_load: float,
    tol: float,
) -> tuple[int, tuple[int, int, int], float, float, float]:
    """Diodes that start conducting now (forward voltage above ``tol``).

    Returns the topology, directions and (i_d, i_q, ip) after they have.
    """
    for _ in range(3):
        if topo == TOPO_NONE:
            best, best_kind = tol, -1
            for kind in range(6, 12):
                value = event_value(f, kind, topo, modes, d, u_dc, i_d, i_q, ip, w, th,
                                    t_load)
                if value > best:
                    best, best_kind = value, kind
            if best_kind < 0:
                break
            topo, d, i_d, i_q, ip = enter_event(f, best_kind, topo, modes, d, i_d, i_q, ip,
                                                th)
        elif topo == TOPO_THREE:
            break
        elif modes[topo] == LEG_OFF:
            up = event_value(f, 4, topo, modes, d, u_dc, i_d, i_q, ip, w, th, t_load)
            down = event_value(f, 5, topo, modes, d, u_dc, i_d, i_q, ip, w, th, t_load)
            if up > tol:
                topo, d, i_d, i_q, ip = enter_event(f, 4, topo, modes, d, i_d, i_q, ip, th)
            elif down > tol:
                topo, d, i_d, i_q, ip = enter_event(f, 5, topo, modes, d, i_d, i_q, ip, th)
            else:
                break
        else:
            break
    return topo, d, i_d, i_q, ip


@kernel
def with_dir(d: tuple[int, int, int], k: int, value: int) -> tuple[int, int, int]:
    """``d`` with entry k replaced."""
    if k == 0:
        return value, d[1], d[2]
    if k == 1:
        return d[0], value, d[2]
    return d[0], d[1], value


@kernel
def enter_pair(
    o: int, modes: tuple[int, int, int], ip: float, direction: int
) -> tuple[int, tuple[int, int, int], float]:
    """The two-phase topology of open phase ``o`` with pair current ``ip`` (sign
    ``direction`` when ip is 0); a pair of diodes at ``|ip| < _EPS_I`` goes out at once."""
    x, y = pair_of(o)
    if ip > 0.0:
        direction = 1
    elif ip < 0.0:
        direction = -1
    d = with_dir(with_dir(with_dir((0, 0, 0), x, direction), y, -direction), o, 0)
    diode = modes[x] == LEG_OFF or modes[y] == LEG_OFF
    if modes[x] == LEG_OPEN or modes[y] == LEG_OPEN or (diode and abs(ip) < _EPS_I
                                                       and direction == 0):
        return TOPO_NONE, (0, 0, 0), 0.0
    return o, d, ip


@kernel
def enter_event(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, kind: int, topo: int, modes: tuple[int, int, int],
    d: tuple[int, int, int], i_d: float, i_q: float, ip: float, th: float,
) -> tuple[int, tuple[int, int, int], float, float, float]:
    """The topology after event ``kind``: (topo, directions, i_d, i_q, ip)."""
    if kind < 3:  # a diode current of three reached zero: that phase opens
        i_abc = phase_currents_dq(i_d, i_q, f[lay.POLES] * th)
        x, y = pair_of(kind)
        ip_new = 0.5 * (i_abc[x] - i_abc[y])
        diode = modes[x] == LEG_OFF or modes[y] == LEG_OFF
        if diode and abs(ip_new) < _EPS_I:
            return TOPO_NONE, (0, 0, 0), 0.0, 0.0, 0.0
        topo2, d2, ip2 = enter_pair(kind, modes, ip_new, 0)
        if topo2 == TOPO_NONE:
            return TOPO_NONE, (0, 0, 0), 0.0, 0.0, 0.0
        return topo2, d2, i_d, i_q, ip2
    if kind == 3:  # the pair current reached zero
        return TOPO_NONE, (0, 0, 0), 0.0, 0.0, 0.0
    if kind < 6:  # the open phase's diode starts: three phases, its current from 0
        return TOPO_THREE, with_dir(d, topo, -1 if kind == 4 else 1), i_d, i_q, ip
    o = (kind - 6) // 2
    direction = 1 if (kind - 6) % 2 == 0 else -1
    topo2, d2, ip2 = enter_pair(o, modes, 0.0, direction)
    return topo2, d2, 0.0, 0.0, ip2


@kernel
def classify(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, n: IntBuffer, modes: tuple[int, int, int], i_d: float, i_q: float,
    th: float,
) -> tuple[int, tuple[int, int, int], float, float, float]:
    """Topology at the start of an interval from the stored state and the leg modes."""
    i_abc = phase_currents(f, n)
    conducting = 0
    d = (0, 0, 0)
    for k in range(3):
        mode = modes[k]
        if mode == LEG_OPEN:
            continue
        if mode != LEG_OFF:
            conducting += 1
            d = with_dir(d, k, 1 if i_abc[k] >= 0.0 else -1)
        elif abs(i_abc[k]) > _EPS_I:
            conducting += 1
            d = with_dir(d, k, 1 if i_abc[k] > 0.0 else -1)
    if conducting == 3:
        return TOPO_THREE, d, i_d, i_q, 0.0
    if conducting == 2:
        o = 0
        for k in range(3):
            if modes[k] == LEG_OPEN or (modes[k] == LEG_OFF and abs(i_abc[k]) <= _EPS_I):
                o = k
        x, y = pair_of(o)
        topo, d2, ip = enter_pair(o, modes, 0.5 * (i_abc[x] - i_abc[y]), 0)
        if topo == TOPO_NONE:
            return TOPO_NONE, (0, 0, 0), 0.0, 0.0, 0.0
        h_alpha, h_beta = pair_h(o)
        c, s = math.cos(f[lay.POLES] * th), math.sin(f[lay.POLES] * th)
        return topo, d2, ip * (h_alpha * c + h_beta * s), ip * (-h_alpha * s + h_beta * c), ip
    return TOPO_NONE, (0, 0, 0), 0.0, 0.0, 0.0


@kernel
def advance_stage(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, n: IntBuffer, samples: FloatBuffer, m_a: int, m_b: int, m_c: int,
    t_end: float,
) -> None:
    """Integrate to ``t_end`` (s) with leg modes ``m_a, m_b, m_c`` (``LEG_*``).

    Samples, load changes and sub-steps as :func:`hil.plant.pmsm.advance_rk4`; returns early
    (at ``f[T]`` < ``t_end``) when a trip latches, so the caller applies the safe state.
    """
    n[lay.N_INTEG] += 1
    modes = (m_a, m_b, m_c)
    free = 0.0 if n[lay.STALL] != 0 else 1.0
    u_dc = f[lay.U_DC]
    h_max = f[lay.H_MAX]
    sample_dt = f[lay.SAMPLE_DT]
    t = f[lay.T]
    i_d, i_q, w, th = f[lay.I_D], f[lay.I_Q], f[lay.OMEGA], f[lay.THETA]
    next_sample_t = n[lay.SAMPLES] * sample_dt
    next_change = next_load_change(f, n, t)
    t_load = load_at(f, n, t)
    topo, d, i_d, i_q, ip = classify(f, n, modes, i_d, i_q, th)
    topo, d, i_d, i_q, ip = start_conduction(f, topo, modes, d, u_dc, i_d, i_q, ip, w, th,
                                             t_load, _TOL_V)
    events = 0
    tripped = False
    ramping = n[lay.LOAD_RAMPS] != 0
    while t < t_end - _EPS_T:
        t_next = min(t_end, next_sample_t, next_change, t + h_max)
        h = t_next - t
        if ramping:  # a ramp: its value at the sub-step's midpoint
            t_load = load_between(f, n, t, t + 0.5 * h)
        s1 = rk4(f, topo, modes, d, u_dc, i_d, i_q, ip, w, th, t_load, h, free)
        first_kind = -1
        if events < _MAX_EVENTS:
            h_first = h
            for kind in range(12):
                if not armed(kind, topo, modes, d):
                    continue
                v1 = event_value(f, kind, topo, modes, d, u_dc, s1[0], s1[1], s1[2], s1[3],
                                 s1[4], t_load)
                if v1 <= 0.0:
                    continue
                # Illinois on the step length: lo keeps v <= 0, hi has v > 0
                lo, hi = 0.0, h
                v_lo = event_value(f, kind, topo, modes, d, u_dc, i_d, i_q, ip, w, th,
                                   t_load)
                v_lo = min(v_lo, 0.0)
                v_hi = v1
                side = 0
                for _ in range(200):
                    if hi - lo <= _ROOT_T:
                        break
                    mid = hi - v_hi * (hi - lo) / (v_hi - v_lo)
                    if not lo < mid < hi:
                        mid = 0.5 * (lo + hi)
                    sm = rk4(f, topo, modes, d, u_dc, i_d, i_q, ip, w, th, t_load, mid, free)
                    vm = event_value(f, kind, topo, modes, d, u_dc, sm[0], sm[1], sm[2], sm[3],
                                     sm[4], t_load)
                    if vm > 0.0:
                        hi, v_hi = mid, vm
                        if side == 1:
                            v_lo *= 0.5
                        side = 1
                    else:
                        lo, v_lo = mid, vm
                        if side == -1:
                            v_hi *= 0.5
                        side = -1
                if hi < h_first:
                    h_first = hi
                    first_kind = kind
            if first_kind >= 0:
                h = h_first
                t_next = t + h
                s1 = rk4(f, topo, modes, d, u_dc, i_d, i_q, ip, w, th, t_load, h, free)
        i_d, i_q, ip, w, th = s1
        t = t_next
        if first_kind >= 0:
            events += 1
            topo, d, i_d, i_q, ip = enter_event(f, first_kind, topo, modes, d, i_d, i_q, ip,
                                                th)
            topo, d, i_d, i_q, ip = start_conduction(f, topo, modes, d, u_dc, i_d, i_q, ip,
                                                     w, th, t_load, _TOL_V)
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
        if trip_check(f, n, i_d, i_q, w, th, t):
            tripped = True
            break
    if not tripped and abs(t - t_end) <= _EPS_T:
        t = t_end
    f[lay.T] = t
    f[lay.I_D] = i_d
    f[lay.I_Q] = i_q
    f[lay.OMEGA] = w
    f[lay.THETA] = th
    f[lay.PAIR_I] = ip
    n[lay.TOPO] = topo
    n[lay.DIR] = d[0]
    n[lay.DIR + 1] = d[1]
    n[lay.DIR + 2] = d[2]
