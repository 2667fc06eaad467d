"""The power stage's circuit: leg modes, conduction topologies and their equations.

The equations :mod:`hil.plant.stage` integrates (with event location) when a leg of the
inverter is off (``LEG_OFF``: both switches off, only its diodes conduct) or disconnected
(``LEG_OPEN``: the ``open_phase`` fault), and one RK4 step in any topology.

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

"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from firmware_model.jit import kernel
from hil.plant import layout as lay
from hil.plant.pmsm import angle_cos_sin, phase_currents_cs

if TYPE_CHECKING:
    from firmware_model.jit import FloatBuffer, IntBuffer

LEG_LOW, LEG_HIGH, LEG_OFF, LEG_OPEN = 0, 1, 2, 3
"""Leg modes: lower switch on (0 V), upper switch on (u_dc), both off (diodes), disconnected."""
TOPO_THREE, TOPO_NONE = 3, -1
"""Conduction topologies (0, 1, 2: that phase open, the other two in series)."""


SQRT3 = math.sqrt(3.0)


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
        c, s = angle_cos_sin(f, f[lay.THETA])
        return phase_currents_cs(f[lay.I_D], f[lay.I_Q], c, s)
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
