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
from hil.plant.motor import PmsmPlant
from hil.plant.params import LoadProfile
from hil.runtime.offline import simulate

if TYPE_CHECKING:
    from hil.config import BenchConfig
    from hil.plant.params import PmsmParams

SUB = 50
"""RK4 steps per 5 µs sample (0.1 µs each)."""
WINDOW = 0.02
"""The issue's replays cover 20 ms (800 control periods of 25 µs)."""

Window = tuple[list[int], tuple[float, float, float, float], LoadProfile]
"""Gate vectors, the plant's (i_d, i_q, omega, theta) at the window's start, its load."""


def closed_loop_window(config: BenchConfig, start: float) -> Window:
    """The gate vectors of ``[start, start + WINDOW]`` of ``config``'s closed loop, the
    plant's state at ``start`` and the load profile from there (times from 0)."""
    result = simulate(config)
    period = config.control_period
    k0 = round(start / period)
    k1 = k0 + round(WINDOW / period)
    log = result.plant
    vectors = [int(v) for v in log.vector[k0:k1]]
    state = (float(log.i_d[k0]), float(log.i_q[k0]), float(log.omega[k0]),
             float(log.theta[k0]))
    load = config.scenario.load
    steps = tuple((t - start, torque) for t, torque in load.steps if start < t < start + WINDOW)
    return vectors, state, LoadProfile(t_load_initial=load.at(start), steps=steps)


def replay(motor: PmsmParams, window: Window, period: float, **plant: object) -> np.ndarray:
    """The 5 µs samples (t, i_d, i_q, omega, theta, t_load) of the product's plant
    (:class:`~hil.plant.motor.PmsmPlant` with ``plant`` options) replaying ``window``."""
    vectors, state, load = window
    pmsm = PmsmPlant(motor, load, **plant)  # type: ignore[arg-type]
    i_d, i_q, omega, theta = state
    pmsm.reset(i_d=i_d, i_q=i_q, omega=omega, theta=theta)
    for k, vector in enumerate(vectors):
        pmsm.advance(*vector_voltage(vector, 48.0), (k + 1) * period)
    return pmsm.drain_samples()


def max_errors(got: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """Largest |error| of the currents (A) and of the speed (rad/s) over the samples."""
    assert got.shape == ref.shape
    assert np.array_equal(got[:, 0], ref[:, 0])  # the same 5 µs instants
    e_i = float(np.max(np.abs(got[:, 1:3] - ref[:, 1:3])))
    e_w = float(np.max(np.abs(got[:, 3] - ref[:, 3])))
    return e_i, e_w


def cycle_text(base: str, window: str) -> str:
    """A paper config's text (``tests.shipped.config_text``) for one of the issue's two
    windows: ``"ramp"`` 0-20 ms of the cycle (from rest, the 4500 rad/s^2 ramp from 5 ms),
    ``"load"`` a ramp from 0 s to 200 rad/s (done at 44.4 ms), the 0.4 N*m step at 60 ms,
    to 70 ms (its window: 50-70 ms)."""
    if window == "ramp":
        return base.replace("duration = 0.35", "duration = 0.02")
    text = base
    for old, new in (("duration = 0.35", "duration = 0.07"),
                     ("load_steps = [[0.15, 0.4], [0.30, 0.2]]", "load_steps = [[0.06, 0.4]]"),
                     ("start = 0.005\nomega_target = 200.0", "start = 0.0\nomega_target = 200.0")):
        assert old in text, old
        text = text.replace(old, new)
    return text


WINDOW_START = {"ramp": 0.0, "load": 0.05}
"""Start (s) of each window in its cycle."""


def converged_samples(motor: PmsmParams, window: Window, period: float, *,
                      u_dc: float = 48.0, sample_dt: float = 5e-6) -> np.ndarray:
    """Samples (t, i_d, i_q, omega, theta, t_load) every ``sample_dt`` of the replay of
    ``window``'s vectors (one per ``period``) from its state."""
    vectors, state, load = window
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
