"""A converged reference integration of the plant model, independent of the product's code.

Classic RK4 in the stationary (alpha-beta) frame, where the voltage of an interval is
constant, on 0.1 µs steps (50 per 5 µs sample: the step's truncation error is ~(0.1/5)^4
= 1.6e-7 of a 5 µs RK4's), with the state updates summed with Kahan compensation so that
rounding does not pile up over 200 000 steps (uncompensated it reaches ~1e-9 A at 40 A
over 20 ms). The load is a step function of the samples' instants (steps on the 5 µs grid).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from hil.plant.inverter import vector_voltage

if TYPE_CHECKING:
    from hil.plant.params import LoadProfile, PmsmParams

SUB = 50
"""RK4 steps per 5 µs sample (0.1 µs each)."""


def converged_samples(motor: PmsmParams, vectors: list[int], state: tuple[float, ...],
                      load: LoadProfile, period: float, *, u_dc: float = 48.0,
                      sample_dt: float = 5e-6) -> np.ndarray:
    """Samples (t, i_d, i_q, omega, theta, t_load) every ``sample_dt`` of the replay of
    ``vectors`` (one per ``period``) from ``state`` = (i_d, i_q, omega, theta)."""
    r, l_d, l_q, psi, p = motor.r_s, motor.l_d, motor.l_q, motor.psi_p, motor.p
    j, b = motor.j_rotor, motor.b_visc
    assert l_d == l_q, "the alpha-beta reference is for L_d = L_q"
    per = round(period / sample_dt)
    h = sample_dt / SUB
    i_d, i_q, w, th = state
    c, s = math.cos(p * th), math.sin(p * th)
    x = [i_d * c - i_q * s, i_d * s + i_q * c, w, th]
    comp = [0.0, 0.0, 0.0, 0.0]

    def f(x: list[float], ua: float, ub: float, t_load: float) -> list[float]:
        ia, ib, w, th = x
        c, s = math.cos(p * th), math.sin(p * th)
        we = p * w * psi
        torque = 1.5 * p * psi * (ib * c - ia * s)
        return [(ua - r * ia + we * s) / l_d, (ub - r * ib - we * c) / l_d,
                (torque - b * w - t_load) / j, w]

    def row(k: int, x: list[float]) -> list[float]:
        ia, ib, w, th = x
        c, s = math.cos(p * th), math.sin(p * th)
        t = k * sample_dt
        return [t, ia * c + ib * s, -ia * s + ib * c, w, th, load.at(t)]

    out = [row(0, x)]
    k = 0
    for vector in vectors:
        ua, ub = vector_voltage(vector, u_dc)
        for _ in range(per):
            t_load = load.at(k * sample_dt)
            for _ in range(SUB):
                k1 = f(x, ua, ub, t_load)
                k2 = f([x[i] + 0.5 * h * k1[i] for i in range(4)], ua, ub, t_load)
                k3 = f([x[i] + 0.5 * h * k2[i] for i in range(4)], ua, ub, t_load)
                k4 = f([x[i] + h * k3[i] for i in range(4)], ua, ub, t_load)
                for i in range(4):  # Kahan: x += dx with the lost low part carried
                    dx = h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) - comp[i]
                    total = x[i] + dx
                    comp[i] = (total - x[i]) - dx
                    x[i] = total
            k += 1
            out.append(row(k, x))
    return np.asarray(out)
