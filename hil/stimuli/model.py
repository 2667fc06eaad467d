"""Analytic discrete-time models of the shipped FOC loops (what a measurement is checked
against).

Current loop (q axis, at standstill or with the back-EMF fed forward): the winding
``L di/dt = u - R i`` under the PWM period's mean voltage held over one period ``T``
(zero-order hold), ``G(z) = b / (z - a)``, ``a = exp(-R T / L)``, ``b = (1 - a) / R``; the
PI ``C(z) = K_p + K_i T z / (z - 1)`` (the integrator includes the present error) plus the
resistive-drop feed-forward ``R i*``:

    T_i(z) = G(z) (C(z) + R) / (1 + G(z) C(z))

With ``actuation_delay_steps = 1`` the duties act one period later and the firmware runs on
the EKF's prediction, so the loop is the same one period later: ``z^-1 T_i(z)``.

Speed loop, open at the current reference (what an ``i_q_ref`` injection measures as
``loop``): ``L(z) = C_w(z) (1 + K_pos T / (z - 1)) T_i(z) k_t T / (J (z - 1))`` with the
speed PI ``C_w(z) = K_p,w + K_i,w T z / (z - 1)``, the position P around it and the rigid
body integrated over the period.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from firmware_model.config import FirmwareConfig


def _z(frequency_hz: NDArray[np.float64], period: float) -> NDArray[np.complex128]:
    return np.asarray(np.exp(2j * np.pi * np.asarray(frequency_hz) * period))


def current_loop(fw: FirmwareConfig, frequency_hz: NDArray[np.float64]
                 ) -> NDArray[np.complex128]:
    """The closed q-current loop ``i_q / i_q*`` of FOC firmware ``fw`` at the frequencies."""
    m, g = fw.motor, fw.foc
    t = 1.0 / g.pwm_frequency
    z = _z(frequency_hz, t)
    a = math.exp(-m.r_s * t / m.l_q)
    b = (1.0 - a) / m.r_s
    plant = b / (z - a)
    pi = g.current_kp + g.current_ki * t * z / (z - 1.0)
    closed = plant * (pi + m.r_s) / (1.0 + plant * pi)
    return np.asarray(closed / z ** fw.actuation_delay_steps)


def speed_open_loop(fw: FirmwareConfig, frequency_hz: NDArray[np.float64]
                    ) -> NDArray[np.complex128]:
    """The speed loop of FOC firmware ``fw`` opened at the current reference."""
    m, g = fw.motor, fw.foc
    t = 1.0 / g.pwm_frequency
    z = _z(frequency_hz, t)
    integ = t / (z - 1.0)
    pi = g.speed_kp + g.speed_ki * t * z / (z - 1.0)
    return np.asarray(pi * (1.0 + g.position_kp * integ) * current_loop(fw, frequency_hz)
                      * m.k_t / m.j_rotor * integ)


def speed_crossover_hz(fw: FirmwareConfig) -> float:
    """Where ``|L|`` of :func:`speed_open_loop` falls through 1 (0 dB), Hz."""
    f = np.geomspace(0.1, 0.45 * fw.foc.pwm_frequency, 20000)
    gain = np.abs(speed_open_loop(fw, f))
    i = int(np.argmax(gain < 1.0))
    lo, hi = math.log(f[i - 1]), math.log(f[i])
    frac = math.log(gain[i - 1]) / (math.log(gain[i - 1]) - math.log(gain[i]))
    return math.exp(lo + frac * (hi - lo))
