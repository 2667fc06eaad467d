"""Power stage with switches off: free-wheeling diodes, open phases, event-driven integration.

When every leg of the inverter is switched (upper or lower switch on) the stage is a
voltage source and :func:`hil.plant.interval.advance` advances the motor. This module
integrates the cases where at least one leg is not: a leg whose two switches are off
(``LEG_OFF``: inverter disabled, "freewheel") conducts only through its diodes, a
disconnected leg (``LEG_OPEN``: the ``open_phase`` fault) never conducts.

Physics (star-connected motor, isolated neutral, ideal diodes, docs/design/spec.md §1 dq model)
-----------------------------------------------------------------------------------------------
A leg with switches off clamps its terminal to 0 V while its phase current flows into
the motor (lower diode) and to u_dc while it flows out (upper diode); at zero current it
floats. Since i_a + i_b + i_c = 0 the circuit is in one of three topologies:

* **three phases conduct** (``TOPO = 3``): every terminal voltage is known, the
  ordinary dq model applies with the alpha-beta voltage of those terminal voltages.
  It ends when the current of a diode-conducting phase reaches zero: that phase opens.
* **two phases in series** (``TOPO = o``, phase o open): i_x = i, i_y = -i, i_o = 0
  *exactly*. With h = alpha-beta of the unit pattern (i_x, i_y, i_o) = (1, -1, 0) and
  (h_d, h_q) its dq components, flux balance along h gives the scalar circuit::

      (h_d^2 L_d + h_q^2 L_q) di/dt = 2/3 (v_x - v_y) - 4/3 r_s i
                                      - 2 h_d h_q p omega (L_d - L_q) i - p omega psi_p h_q

  (for L_d = L_q = L: 2 L di/dt = v_x - v_y - 2 r_s i - (e_x - e_y)). The open
  terminal floats at ``lambda`` (the component of the flux balance along phase o's
  axis a = (a_d, a_q))::

      lambda = 3/2 [(a_d h_d L_d + a_q h_q L_q) di/dt + i p omega (L_d - L_q)(a_d h_q + a_q h_d)
                    + e_o] + (v_x + v_y) / 2,      e_o = p omega psi_p a_q

  A diode of phase o starts conducting when lambda leaves [0, u_dc] (three phases
  again); the pair stops when i reaches zero (if one of its legs is a diode).
* **no current** (``TOPO = -1``): only the mechanics move. A pair x, y starts
  conducting with i_x > 0 when v_x(+) - v_y(-) > e_x - e_y, where v(+) / v(-) are the
  terminal voltages a leg gives a positive / negative current (diode: 0 / u_dc): back-EMF
  braking (uncontrolled rectification) once a line back-EMF exceeds u_dc.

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

LEG_LOW, LEG_HIGH, LEG_OFF, LEG_OPEN = 0, 1, 2, 3
"""Leg modes: lower switch on (0 V), upper switch on (u_dc), both off (diodes), disconnected."""
TOPO_THREE, TOPO_NONE = 3, -1
"""Conduction topologies (0, 1, 2: that phase open, the other two in series)."""

SQRT3 = math.sqrt(3.0)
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
def axis(k: int) -> tuple[float, float]:
    """Alpha-beta unit vector of phase k's axis (0 = a, 1 = b, 2 = c)."""
    if k == 0:
        return 1.0, 0.0
    if k == 1:
        return -0.5, 0.5 * SQRT3
    return -0.5, -0.5 * SQRT3


@kernel
def pair_of(o: int) -> tuple[int, int]:
    """The two phases (x, y) in order a, b, c that conduct when phase ``o`` is open."""
    if o == 0:
        return 1, 2
    if o == 1:
        return 0, 2
    return 0, 1


@kernel
def leg_voltage(mode: int, direction: int, u_dc: float) -> float:
    """Terminal voltage (V) of a leg in ``mode`` carrying a current of sign ``direction``."""
    if mode == LEG_HIGH:
        return u_dc
    if mode == LEG_LOW:
        return 0.0
    return 0.0 if direction > 0 else u_dc


@kernel
def phase_currents(f: FloatBuffer, n: IntBuffer) -> tuple[float, float, float]:
    """True phase currents i_a, i_b, i_c (A) of the stored state (exact 0 for an open phase)."""
    topo = n[lay.TOPO]
    if topo == TOPO_NONE:
        return 0.0, 0.0, 0.0
    if topo == TOPO_THREE:
        return phase_currents_dq(f[lay.I_D], f[lay.I_Q], f[lay.POLES] * f[lay.THETA])
    ip = f[lay.PAIR_I]
    if topo == 0:
        return 0.0, ip, -ip
    if topo == 1:
        return ip, 0.0, -ip
    return ip, -ip, 0.0


@kernel
def pair_h(o: int) -> tuple[float, float]:
    """Alpha-beta current of the pattern i_x = 1, i_y = -1, i_o = 0 (amplitude-invariant)."""
    x, y = pair_of(o)
    ax, bx = axis(x)
    ay, by = axis(y)
    return 2.0 / 3.0 * (ax - ay), 2.0 / 3.0 * (bx - by)


@kernel
def dq_rhs(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, u_alpha: float, u_beta: float, i_d: float, i_q: float, w: float,
    th: float, t_load: float,
) -> tuple[float, float, float]:
    """di_d/dt, di_q/dt (A/s), domega/dt (rad/s^2) of the dq model (as pmsm.advance_rk4)."""
    p = f[lay.POLES]
    l_d, l_q, psi = f[lay.L_D], f[lay.L_Q], f[lay.PSI_P]
    c, s = math.cos(p * th), math.sin(p * th)
    u_d = u_alpha * c + u_beta * s
    u_q = -u_alpha * s + u_beta * c
    pw = p * w
    did = (u_d - f[lay.R_S] * i_d + pw * l_q * i_q) / l_d
    diq = (u_q - f[lay.R_S] * i_q - pw * (l_d * i_d + psi)) / l_q
    dw = (1.5 * p * (psi * i_q + (l_d - l_q) * i_d * i_q) - f[lay.B_VISC] * w
          - t_load) / f[lay.J_ROTOR]
    return did, diq, dw


@kernel
def pair_rhs(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, o: int, v_xy: float, ip: float, w: float, th: float, t_load: float,
) -> tuple[float, float, float, float]:
    """Two-phase circuit (phase ``o`` open): di/dt (A/s), domega/dt, and i_d, i_q (A)."""
    p = f[lay.POLES]
    l_d, l_q, psi = f[lay.L_D], f[lay.L_Q], f[lay.PSI_P]
    h_alpha, h_beta = pair_h(o)
    c, s = math.cos(p * th), math.sin(p * th)
    h_d = h_alpha * c + h_beta * s
    h_q = -h_alpha * s + h_beta * c
    pw = p * w
    l_h = h_d * h_d * l_d + h_q * h_q * l_q
    dip = (2.0 / 3.0 * v_xy - 4.0 / 3.0 * f[lay.R_S] * ip
           - 2.0 * h_d * h_q * pw * (l_d - l_q) * ip - pw * psi * h_q) / l_h
    i_d = ip * h_d
    i_q = ip * h_q
    dw = (1.5 * p * (psi * i_q + (l_d - l_q) * i_d * i_q) - f[lay.B_VISC] * w
          - t_load) / f[lay.J_ROTOR]
    return dip, dw, i_d, i_q


@kernel
def open_voltage(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, o: int, v_x: float, v_y: float, ip: float, dip: float, w: float,
    th: float,
) -> float:
    """Terminal voltage (V) at which open phase ``o`` floats in the two-phase circuit."""
    p: float = f[lay.POLES]
    l_d: float = f[lay.L_D]
    l_q: float = f[lay.L_Q]
    h_alpha, h_beta = pair_h(o)
    a_alpha, a_beta = axis(o)
    c, s = math.cos(p * th), math.sin(p * th)
    h_d = h_alpha * c + h_beta * s
    h_q = -h_alpha * s + h_beta * c
    a_d = a_alpha * c + a_beta * s
    a_q = -a_alpha * s + a_beta * c
    pw = p * w
    psi: float = f[lay.PSI_P]
    return (1.5 * ((a_d * h_d * l_d + a_q * h_q * l_q) * dip
                   + ip * pw * (l_d - l_q) * (a_d * h_q + a_q * h_d)
                   + pw * psi * a_q)
            + 0.5 * (v_x + v_y))


@kernel
def phase_emf(f: FloatBuffer, k: int, w: float, th: float) -> float:
    """Back-EMF of phase k (V, amplitude-invariant: e = d psi_pm / dt along the axis)."""
    p: float = f[lay.POLES]
    a_alpha, a_beta = axis(k)
    c, s = math.cos(p * th), math.sin(p * th)
    psi: float = f[lay.PSI_P]
    return p * w * psi * (-a_alpha * s + a_beta * c)


@kernel
def pair_drive(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, modes: tuple[int, int, int], x: int, y: int, u_dc: float, w: float,
    th: float,
) -> float:
    """Net voltage (V) driving a current into phase x and out of phase y from rest.

    > 0: that pair starts conducting (both legs must not be open).
    """
    if modes[x] == LEG_OPEN or modes[y] == LEG_OPEN:
        return -math.inf
    v_x = leg_voltage(modes[x], 1, u_dc)
    v_y = leg_voltage(modes[y], -1, u_dc)
    return v_x - v_y - (phase_emf(f, x, w, th) - phase_emf(f, y, w, th))


@kernel
def three_voltage(
    modes: tuple[int, int, int], d: tuple[int, int, int], u_dc: float
) -> tuple[float, float]:
    """Alpha-beta voltage (V) of three conducting legs (diodes by their current signs)."""
    v_a = leg_voltage(modes[0], d[0], u_dc)
    v_b = leg_voltage(modes[1], d[1], u_dc)
    v_c = leg_voltage(modes[2], d[2], u_dc)
    return (2.0 * v_a - v_b - v_c) / 3.0, (v_b - v_c) / SQRT3


@kernel
def pair_voltages(
    modes: tuple[int, int, int], o: int, direction: int, u_dc: float
) -> tuple[float, float]:
    """Terminal voltages (V) of the conducting pair of ``o`` for a pair current of sign
    ``direction`` (positive into the first phase)."""
    x, y = pair_of(o)
    return leg_voltage(modes[x], direction, u_dc), leg_voltage(modes[y], -direction, u_dc)


@kernel
def rk4(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, topo: int, modes: tuple[int, int, int], d: tuple[int, int, int],
    u_dc: float, i_d: float, i_q: float, ip: float, w: float, th: float, t_load: float,
    h: float, free: float,
) -> tuple[float, float, float, float, float]:
    """One RK4 step of length ``h`` in topology ``topo``: (i_d, i_q, ip, omega, theta).

    ``free`` is 1.0, or 0.0 for a locked rotor (``stall``: domega/dt forced to 0).
    """
    h2 = 0.5 * h
    h6 = h / 6.0
    if topo == TOPO_THREE:
        ua, ub = three_voltage(modes, d, u_dc)
        a1, b1, c1 = dq_rhs(f, ua, ub, i_d, i_q, w, th, t_load)
        c1 *= free
        w2 = w + h2 * c1
        a2, b2, c2 = dq_rhs(f, ua, ub, i_d + h2 * a1, i_q + h2 * b1, w2, th + h2 * w, t_load)
        c2 *= free
        w3 = w + h2 * c2
        a3, b3, c3 = dq_rhs(f, ua, ub, i_d + h2 * a2, i_q + h2 * b2, w3, th + h2 * w2, t_load)
        c3 *= free
        w4 = w + h * c3
        a4, b4, c4 = dq_rhs(f, ua, ub, i_d + h * a3, i_q + h * b3, w4, th + h * w3, t_load)
        c4 *= free
        return (i_d + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4),
                i_q + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4), ip,
                w + h6 * (c1 + 2.0 * c2 + 2.0 * c3 + c4),
                th + h6 * (w + 2.0 * w2 + 2.0 * w3 + w4))
    if topo == TOPO_NONE:
        inv_j = free / f[lay.J_ROTOR]
        b = f[lay.B_VISC]
        c1 = (-b * w - t_load) * inv_j
        w2 = w + h2 * c1
        c2 = (-b * w2 - t_load) * inv_j
        w3 = w + h2 * c2
        c3 = (-b * w3 - t_load) * inv_j
        w4 = w + h * c3
        c4 = (-b * w4 - t_load) * inv_j
        return (0.0, 0.0, 0.0, w + h6 * (c1 + 2.0 * c2 + 2.0 * c3 + c4),
                th + h6 * (w + 2.0 * w2 + 2.0 * w3 + w4))
    x, y = pair_of(topo)
    direction = d[x]
    v_x = leg_voltage(modes[x], direction, u_dc)
    v_y = leg_voltage(modes[y], -direction, u_dc)
    v_xy = v_x - v_y
    a1, c1, _, _ = pair_rhs(f, topo, v_xy, ip, w, th, t_load)
    c1 *= free
    w2 = w + h2 * c1
    a2, c2, _, _ = pair_rhs(f, topo, v_xy, ip + h2 * a1, w2, th + h2 * w, t_load)
    c2 *= free
    w3 = w + h2 * c2
    a3, c3, _, _ = pair_rhs(f, topo, v_xy, ip + h2 * a2, w3, th + h2 * w2, t_load)
    c3 *= free
    w4 = w + h * c3
    a4, c4, _, _ = pair_rhs(f, topo, v_xy, ip + h * a3, w4, th + h * w3, t_load)
    c4 *= free
    ip1 = ip + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    w1 = w + h6 * (c1 + 2.0 * c2 + 2.0 * c3 + c4)
    th1 = th + h6 * (w + 2.0 * w2 + 2.0 * w3 + w4)
    _, _, i_d1, i_q1 = pair_rhs(f, topo, v_xy, ip1, w1, th1, t_load)
    return i_d1, i_q1, ip1, w1, th1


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
