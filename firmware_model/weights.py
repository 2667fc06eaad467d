"""Weights of cost (17): paper Table II in two readings, and pole-placement design.

Near its operating point cost (17) acts like a linear controller on the
q current reached at the end of the step (docs/design/spec.md §1). With ``T`` the sampling step,
the sensitivities of the predicted speed and position to that current are
``c_omega = T k_t / (2 J)`` and ``c_theta = T^2 k_t / (6 J)``; minimising (17) over
a continuous ``i_q`` gives ``i_q = i_ff + K_theta e_theta + K_omega e_omega`` with::

    K_omega = w2 c_omega / w3   (A*s/rad),   K_theta = w1 c_theta / w3   (A/rad)

so the position loop is ``s^2 + (K_omega k_t / J) s + K_theta k_t / J``.

Table II read in SI mechanical units gives zeta ~ 0.07 (an oscillation of
~ +-0.035 rad). Read with theta and omega in *electrical* units (w1 and w2 times
p^2) it gives zeta ~ 0.33 and works well.

Examples
--------
>>> from firmware_model.config import MotorModel
>>> m = MotorModel(r_s=0.12, l_d=3.3e-4, l_q=3.3e-4, psi_p=0.07 / 7.5, p=5,
...                j_rotor=5.88e-4, b_visc=1e-4)
>>> w = design_position_weights(m, 25e-6, omega_n=200.0, zeta=1.0, w3=5e-6, w4=3e-6)
>>> wn, zeta = position_loop(m, 25e-6, w)
>>> round(wn, 6), round(zeta, 6)
(200.0, 1.0)
"""

from __future__ import annotations

import enum
import math

from firmware_model.config import MotorModel, MpcWeights

PAPER_W1 = 1e4
PAPER_W2 = 2e-4
PAPER_W3 = 5e-6
PAPER_W4 = 3e-6

OMEGA_N = 350.0
"""Default natural frequency of the designed position loop, rad/s (about the stiffness of
P+MPC at 100 1/s; the fastest that leaves the 0.4 N*m load step's dip inside 0.6 rad/s)."""
ZETA = 1.0
"""Default damping of the designed position loop."""
OMEGA_C = 2000.0
"""Default pole of the designed speed loop of P+MPC, rad/s (20x its 100 1/s position P)."""


class WeightReading(enum.Enum):
    """How the paper's Table II weights are read."""

    SI = "si"
    """theta, omega in mechanical SI units (rad, rad/s): weakly damped."""
    ELECTRICAL = "electrical"
    """theta, omega in electrical units: w1, w2 scaled by p^2."""


def sensitivities(motor: MotorModel, t_s: float) -> tuple[float, float]:
    """``(c_omega, c_theta)``: d omega+/d i_q+ (rad/s/A) and d theta+/d i_q+ (rad/A)."""
    k_t = motor.k_t
    return t_s * k_t / (2.0 * motor.j_rotor), t_s * t_s * k_t / (6.0 * motor.j_rotor)


def equivalent_gains(motor: MotorModel, t_s: float, weights: MpcWeights) -> tuple[float, float]:
    """``(K_theta A/rad, K_omega A*s/rad)`` of the linearised cost (17)."""
    c_w, c_th = sensitivities(motor, t_s)
    return weights.w1 * c_th / weights.w3, weights.w2 * c_w / weights.w3


def position_loop(motor: MotorModel, t_s: float, weights: MpcWeights) -> tuple[float, float]:
    """Natural frequency (rad/s) and damping of the linearised position loop.

    Raises
    ------
    ValueError
        If ``w1 = 0`` (no position term: use :func:`speed_loop_bandwidth`).
    """
    k_th, k_w = equivalent_gains(motor, t_s, weights)
    a0 = k_th * motor.k_t / motor.j_rotor
    a1 = k_w * motor.k_t / motor.j_rotor
    if not a0 > 0.0:
        raise ValueError("w1 must be > 0 for a position loop")
    omega_n = math.sqrt(a0)
    return omega_n, a1 / (2.0 * omega_n)


def speed_loop_bandwidth(motor: MotorModel, t_s: float, weights: MpcWeights) -> float:
    """Pole (rad/s) of the linearised speed loop ``s + K_omega k_t / J``."""
    _k_th, k_w = equivalent_gains(motor, t_s, weights)
    return k_w * motor.k_t / motor.j_rotor


def design_position_weights(  # noqa: PLR0917  (signature fixed by the bench API)
    motor: MotorModel, t_s: float, omega_n: float, zeta: float, w3: float, w4: float
) -> MpcWeights:
    """w1, w2 that place the linearised position loop at ``(omega_n rad/s, zeta)``.

    Parameters
    ----------
    motor : MotorModel
        Firmware motor model (k_t, J).
    t_s : float
        Sampling step, s.
    omega_n : float
        Natural frequency, rad/s (> 0).
    zeta : float
        Damping ratio (>= 0).
    w3, w4 : float
        q- and d-current weights, 1/A^2 (> 0 and >= 0).

    Raises
    ------
    ValueError
        On a non-positive ``omega_n``, ``t_s`` or ``w3``, or a negative ``zeta``.
    """
    if not (omega_n > 0.0 and t_s > 0.0 and w3 > 0.0 and zeta >= 0.0 and w4 >= 0.0):
        raise ValueError("need omega_n > 0, t_s > 0, w3 > 0, zeta >= 0, w4 >= 0")
    c_w, c_th = sensitivities(motor, t_s)
    gain = motor.j_rotor / motor.k_t
    k_th = omega_n * omega_n * gain
    k_w = 2.0 * zeta * omega_n * gain
    return MpcWeights(w1=k_th * w3 / c_th, w2=k_w * w3 / c_w, w3=w3, w4=w4)


def design_speed_weights(
    motor: MotorModel, t_s: float, omega_c: float, w3: float, w4: float
) -> MpcWeights:
    """w2 that puts the linearised speed loop's pole at ``omega_c`` (rad/s); w1 = 0.

    For P+MPC the outer P position gain (1/s) should be well below ``omega_c``.

    Raises
    ------
    ValueError
        On a non-positive ``omega_c``, ``t_s`` or ``w3``.
    """
    if not (omega_c > 0.0 and t_s > 0.0 and w3 > 0.0 and w4 >= 0.0):
        raise ValueError("need omega_c > 0, t_s > 0, w3 > 0, w4 >= 0")
    c_w, _c_th = sensitivities(motor, t_s)
    k_w = omega_c * motor.j_rotor / motor.k_t
    return MpcWeights(w1=0.0, w2=k_w * w3 / c_w, w3=w3, w4=w4)


def paper_weights(
    reading: WeightReading, pole_pairs: int, *, speed_variant: bool = False
) -> MpcWeights:
    """Table II weights (w1 = 1e4, w2 = 2e-4, w3 = 5e-6, w4 = 3e-6) in a given reading.

    ``ELECTRICAL`` multiplies w1 and w2 by ``pole_pairs**2``; ``speed_variant``
    sets w1 = 0 (P+MPC uses w2..w4 only).
    """
    scale = float(pole_pairs * pole_pairs) if reading is WeightReading.ELECTRICAL else 1.0
    w1 = 0.0 if speed_variant else PAPER_W1 * scale
    return MpcWeights(w1=w1, w2=PAPER_W2 * scale, w3=PAPER_W3, w4=PAPER_W4)
