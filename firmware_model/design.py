"""Controller and observer design from the motor, the sensors and the sampling periods.

Two designs, both pure functions of physical data (no tuning constant depends on one
motor):

* :func:`design_ekf`: the EKF's noise covariances. Measurement noise from the sensor
  model (current noise and ADC LSB, encoder resolution); process noise on the
  currents from the voltage the model does not know; and the mechanical process
  noise from a **load-observer settling time** ``load_settling_s`` (s), scaled by
  ``J`` and ``T_s`` so the same setting settles the load estimate equally fast on
  any motor.
* :func:`design_foc`: cascade FOC gains: current PI by the technical optimum
  (pole-zero cancellation of ``R/L``, loop gain for ``1/(2 T_sigma)``), speed PI by
  the symmetric optimum, P position an octave below the speed PI's integral corner.

Load observer (why it scales). The mechanical part of the filter is
``theta' = omega``, ``omega' = (k_t i_q - B omega - T_l)/J``, ``T_l' = w_T`` (random
walk) with the angle measured. Its steady-state Kalman gain depends only on the
ratios of the noise spectral densities to the measurement's, ``R = r_theta T``:
``Q_a / R = omega_o^6`` for the load acceleration ``T_l / J`` (``Q_a = q_t_load /
(J^2 T)``), ``Q_omega / R = omega_w^4`` and ``Q_theta / R = omega_th^2``. Fixing the
three frequencies as multiples of one observer frequency ``omega_o = KAPPA /
load_settling_s`` gives the same error dynamics, in seconds, for every ``J``, ``T``
and encoder::

    q_t_load = J^2 T^2 r_theta omega_o^6,  q_omega = T^2 r_theta (0.35 omega_o)^4,
    q_theta  = T^2 r_theta (2 omega_o)^2

``KAPPA`` = 4.55 was calibrated once, on the paper motor's 0.4 N*m step at 200 rad/s
(``omega_o`` = 2275 rad/s at 2 ms). Measured with the default 1.5 ms (``omega_o`` = 3033
rad/s), the 0.5 ms trailing mean of the estimate enters and stays within +-5 % of the step
1.8-2.9 ms after it on the paper motor (seeds 1-5; the trailing mean itself adds
~0.25 ms) and 1.6-2.9 ms on a small 24 V motor; on a 3.4x heavier drive 2.5 ms on seeds
1, 2, 4 but ~19 ms on seeds 3 and 5, whose noise leaves the band (``scripts/figures.py``,
README "Any motor"). The frequency
ratios (0.35 on speed, 2 on angle) keep the speed random walk small against the load
random walk, so a load step is read as a load step, and let the angle follow the
encoder's one-count steps. Why 1.5 ms: faster settling buys a smaller speed dip but a
noisier estimate (its noise grows as ``J omega_o^2.5``); at 1.2 ms the noise at
200 rad/s no longer stays inside +-5 % of the paper's 0.4 N*m step, and at 2 ms the
observer's ~6 % overshoot leaves the band for more than 3 ms on the other two motors.
At standstill the estimate does not settle to +-5 % of a small step: the rotor hunts
over 1-3 encoder counts and each count step reads as a load change (see README).

Examples
--------
>>> from firmware_model.config import MotorModel, SensorModel
>>> m = MotorModel(r_s=0.12, l_d=3.3e-4, l_q=3.3e-4, psi_p=0.07 / 7.5, p=5,
...                j_rotor=5.88e-4, b_visc=1e-4)
>>> g = design_foc(m, pwm_frequency=10_000.0)
>>> round(g.current_kp, 3), round(g.current_ki, 1), round(g.speed_kp, 2), round(g.speed_ki)
(1.65, 600.0, 7.0, 1458)
>>> t = design_ekf(m, 25e-6, SensorModel(), u_dc=48.0, load_settling_s=2e-3)
>>> round(t.r_theta / (2 * 3.141592653589793 / 65536) ** 2 * 12, 6)
1.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_model.config import EkfTuning, FocTuning, MotorModel, SensorModel

LOAD_SETTLING_S = 1.5e-3
"""Default settling time of the load-torque estimate of the MPC firmware, s (module doc)."""
LOAD_SETTLING_FOC_S = 2e-3
"""Default for FOC, s: its speed loop feeds the load estimate forward at every PWM period
(:mod:`firmware_model.foc`), so the estimate's noise goes straight into i_q*; at 1.5 ms
the paper cycle's i_q ripple grows 0.30 -> 0.37 A (position error RMS 4.1e-4 -> 4.7e-4
rad, seeds 1-3), at 2.5-3 ms the speed dip at the 0.4 N*m step grows 0.58 -> 0.65-0.74
rad/s (``scripts/figures.py``, README "Any motor")."""
KAPPA = 4.55
"""``omega_o * load_settling_s`` of the load observer (calibrated, see module doc)."""
SPEED_RATIO = 0.35
"""``omega_w / omega_o``: speed random-walk frequency against the load's."""
ANGLE_RATIO = 2.0
"""``omega_th / omega_o``: angle random-walk frequency against the load's."""
LOAD_QUIET_SETTLING_S = 8e-3
"""Default settling time the MPC firmware's two-mode load observer keeps while nothing
happens, s (:mod:`firmware_model.load_observer`): 100x quieter at standstill than the
1.5 ms filter, and a step it notices is taken up at the fast pace
(``scripts/observer_study.py``, README "Any motor"). 0 turns the observer off."""
J_UNCERTAINTY = 0.25
"""Relative uncertainty of the firmware's J (motor + load) the designed EKF allows for: at
each step ``d_alpha`` of the reference's acceleration the load variance grows by
``(J_UNCERTAINTY J d_alpha)^2``, so a J error (the acceleration feed-forward short by it)
is taken up by the load state at once instead of at the random walk's pace. Motor
inertias are known from data sheets; the load's often to +-20-30 % only. Measured
(``scripts/figures.py --only mismatch``): with the plant's J +20 %, R +30 % and a 2 deg
encoder offset the position error grows 1.98x -> 1.65x (full MPC), 2.15x -> 1.95x
(P+MPC); matched runs unchanged within the seeds' spread."""
VOLTAGE_ERROR_RATIO = 0.0275
"""Voltage the current model does not know, as a fraction of U_dc (dead time, device
drops and the Taylor model's error of a real inverter; 1.32 V at 48 V)."""

SPEED_LOOP_A = 4.0
"""Symmetric-optimum spacing ``a`` of the speed PI (phase margin ~62 deg, zeta 1.5)."""
SPEED_DELAY_PERIODS = 3.0
"""Equivalent delay of the closed current loop plus the speed estimate, in PWM periods:
``2 T_sigma`` of the technical optimum (``T_sigma = T_pwm``) + one period of estimation."""


@dataclass(frozen=True, slots=True, kw_only=True)
class FocDesign:
    """Designed FOC gains and the loop figures they come from.

    ========================  ======  ==============================================
    ``gains``                 -       :class:`FocTuning` (gains, PWM frequency)
    ``current_bandwidth``     rad/s   closed current loop, ``1 / (2 T_sigma)``
    ``speed_crossover``       rad/s   symmetric optimum, ``1 / (a T_e)``
    ``speed_integral_time``   s       ``T_i = a^2 T_e``
    ``position_bandwidth``    rad/s   the P position gain (``1 / (2 T_i)``)
    ========================  ======  ==============================================
    """

    gains: FocTuning
    current_bandwidth: float
    speed_crossover: float
    speed_integral_time: float
    position_bandwidth: float


def design_foc_loops(motor: MotorModel, pwm_frequency: float) -> FocDesign:
    """FOC gains from the motor and the PWM period, with the loop figures.

    Current PI (technical optimum, pole-zero cancellation): ``K_p = L / (2 T_sigma)``,
    ``K_i = R / (2 T_sigma)``, ``T_sigma = T_pwm``; ``K_i / K_p = R / L`` cancels the
    winding's pole (``L = L_q``; the d axis uses the same gains). Speed PI (symmetric
    optimum on ``k_t / (J s)`` behind ``T_e = 3 T_pwm``): ``K_p = J / (a k_t T_e)``,
    ``T_i = a^2 T_e``, ``K_i = K_p / T_i``. Position P: ``1 / (2 T_i)``.

    Raises
    ------
    ValueError
        If ``pwm_frequency`` is not > 0.
    """
    if not pwm_frequency > 0.0:
        raise ValueError(f"pwm_frequency must be > 0, got {pwm_frequency!r}")
    t_sigma = 1.0 / pwm_frequency
    current_kp = motor.l_q / (2.0 * t_sigma)
    current_ki = motor.r_s / (2.0 * t_sigma)
    t_e = SPEED_DELAY_PERIODS * t_sigma
    a = SPEED_LOOP_A
    speed_kp = motor.j_rotor / (a * motor.k_t * t_e)
    t_i = a * a * t_e
    speed_ki = speed_kp / t_i
    position_kp = 1.0 / (2.0 * t_i)
    gains = FocTuning(pwm_frequency=pwm_frequency, current_kp=current_kp,
                      current_ki=current_ki, speed_kp=speed_kp, speed_ki=speed_ki,
                      position_kp=position_kp)
    return FocDesign(gains=gains, current_bandwidth=1.0 / (2.0 * t_sigma),
                     speed_crossover=1.0 / (a * t_e), speed_integral_time=t_i,
                     position_bandwidth=position_kp)


def design_foc(motor: MotorModel, pwm_frequency: float) -> FocTuning:
    """The gains of :func:`design_foc_loops`."""
    return design_foc_loops(motor, pwm_frequency).gains


def current_measurement_variance(sensors: SensorModel) -> float:
    """Variance of the measured i_d, i_q, A^2: ``4/3 (sigma^2 + LSB^2 / 12)``.

    Each phase code carries white noise ``sigma`` and the ADC's rounding
    (``LSB^2/12``); i_alpha = i_a has that variance, i_beta = (i_a + 2 i_b)/sqrt(3)
    5/3 of it, and Park mixes the two: 4/3 on average over the angle.
    """
    return 4.0 / 3.0 * (sensors.current_noise_std ** 2 + sensors.adc_lsb ** 2 / 12.0)


def angle_measurement_variance(sensors: SensorModel) -> float:
    """Variance of the decoded encoder angle, rad^2: one count squared / 12."""
    count = 2.0 * math.pi / sensors.encoder_counts
    return count * count / 12.0


def design_ekf(
    motor: MotorModel, t_s: float, sensors: SensorModel, *, u_dc: float,
    load_settling_s: float = LOAD_SETTLING_S, j_uncertainty: float = J_UNCERTAINTY,
    load_quiet_settling_s: float = 0.0,
) -> EkfTuning:
    """EKF covariances per step ``t_s`` from the sensors and a load settling time.

    Parameters
    ----------
    motor : MotorModel
        The firmware's model (``J``, ``L_q`` used).
    t_s : float
        Filter step, s.
    sensors : SensorModel
        Current noise, ADC LSB, encoder counts.
    u_dc : float
        DC link, V (scales the current model's voltage uncertainty).
    load_settling_s : float
        Settling time of the load estimate (5 % band), s.
    j_uncertainty : float
        Relative uncertainty of ``J`` (:data:`J_UNCERTAINTY`).
    load_quiet_settling_s : float
        Settling time of the two-mode load observer while nothing happens, s
        (:data:`LOAD_QUIET_SETTLING_S` for MPC); 0: no such observer.

    Raises
    ------
    ValueError
        On a non-positive ``t_s``, ``u_dc`` or ``load_settling_s``.
    """
    if not (t_s > 0.0 and u_dc > 0.0 and load_settling_s > 0.0):
        raise ValueError("need t_s > 0, u_dc > 0 and load_settling_s > 0")
    if not load_quiet_settling_s >= 0.0:
        raise ValueError("need load_quiet_settling_s >= 0")
    r_i = current_measurement_variance(sensors)
    r_theta = angle_measurement_variance(sensors)
    di = VOLTAGE_ERROR_RATIO * u_dc * t_s / min(motor.l_d, motor.l_q)
    omega_o = KAPPA / load_settling_s
    base = t_s * t_s * r_theta
    return EkfTuning(
        q_i=di * di,
        q_omega=base * (SPEED_RATIO * omega_o) ** 4,
        q_theta=base * (ANGLE_RATIO * omega_o) ** 2,
        q_t_load=motor.j_rotor ** 2 * base * omega_o ** 6,
        r_i=r_i,
        r_theta=r_theta,
        j_uncertainty=j_uncertainty,
        q_t_load_quiet=(motor.j_rotor ** 2 * base * (KAPPA / load_quiet_settling_s) ** 6
                        if load_quiet_settling_s > 0.0 else 0.0),
    )


def load_observer_frequency(motor: MotorModel, t_s: float, tuning: EkfTuning) -> float:
    """``omega_o`` (rad/s) of any tuning: ``(q_t_load / (J^2 T^2 r_theta))^(1/6)``."""
    return float((tuning.q_t_load / (motor.j_rotor ** 2 * t_s * t_s * tuning.r_theta))
                 ** (1.0 / 6.0))
