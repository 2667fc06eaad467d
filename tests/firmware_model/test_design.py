"""Controller and observer design from the motor: FOC gains and EKF covariances."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from firmware_model import design
from firmware_model.config import EkfTuning, MotorModel, SensorModel


def test_foc_design_reproduces_the_shipped_paper_gains(motor: MotorModel) -> None:
    d = design.design_foc_loops(motor, pwm_frequency=10_000.0)
    g = d.gains
    # docs/design/spec.md §1 starting values: current PI L/(2 T) = 1.65 V/A, R/(2 T) = 600 V/(A*s);
    # speed PI by symmetric optimum 7.0 A*s/rad, 1458 A/rad (rounded to 4 digits there)
    assert g.current_kp == pytest.approx(1.65, rel=1e-12)
    assert g.current_ki == pytest.approx(600.0, rel=1e-12)
    assert g.speed_kp == pytest.approx(7.0, rel=1e-12)
    assert g.speed_ki == pytest.approx(1458.0, abs=0.5)
    # position P 1/(2 T_i) = 104.2 1/s against the shipped round 100 1/s
    assert g.position_kp == pytest.approx(100.0, rel=0.05)
    assert d.current_bandwidth == pytest.approx(5000.0)
    assert d.speed_crossover == pytest.approx(1.0 / (4 * 3e-4))


def test_foc_design_tracks_the_motor(motor: MotorModel) -> None:
    base = design.design_foc(motor, 10_000.0)
    other = dataclasses.replace(motor, r_s=0.5, l_d=0.4e-3, l_q=0.4e-3, j_rotor=3 * motor.j_rotor,
                                psi_p=0.05 / 6.0, p=4)
    g = design.design_foc(other, 10_000.0)
    # pole-zero cancellation: the PI's zero K_i/K_p is the winding's pole R/L
    assert g.current_ki / g.current_kp == pytest.approx(other.r_s / other.l_q)
    assert base.current_ki / base.current_kp == pytest.approx(motor.r_s / motor.l_q)
    # the same closed current loop (gain K_p / L) whatever L is
    assert g.current_kp / other.l_q == pytest.approx(base.current_kp / motor.l_q)
    # the speed loop gain K_p k_t / J is kept: K_p scales with J / k_t
    assert g.speed_kp * other.k_t / other.j_rotor == pytest.approx(
        base.speed_kp * motor.k_t / motor.j_rotor)
    assert g.speed_kp / g.speed_ki == pytest.approx(base.speed_kp / base.speed_ki)
    # a faster PWM makes every loop faster
    fast = design.design_foc(motor, 20_000.0)
    assert fast.current_kp == pytest.approx(2 * base.current_kp)
    assert fast.speed_kp == pytest.approx(2 * base.speed_kp)
    assert fast.position_kp == pytest.approx(2 * base.position_kp)
    with pytest.raises(ValueError, match="pwm_frequency"):
        design.design_foc(motor, 0.0)


def test_measurement_variances_follow_the_sensor_model() -> None:
    s = SensorModel(adc_lsb=1 / 32, encoder_counts=65536, current_noise_std=0.05)
    assert design.current_measurement_variance(s) == pytest.approx(
        4 / 3 * (0.05**2 + (1 / 32) ** 2 / 12))
    assert design.angle_measurement_variance(s) == pytest.approx((2 * math.pi / 65536) ** 2 / 12)
    coarse = dataclasses.replace(s, encoder_counts=4096)
    assert design.angle_measurement_variance(coarse) == pytest.approx(
        256 * design.angle_measurement_variance(s))


def _mechanical_poles(motor: MotorModel, dt: float, t: EkfTuning) -> np.ndarray:
    """Continuous-time poles (rad/s) of the steady-state Kalman filter of the mechanics.

    x = [theta, omega, t_load], theta measured; the discrete model of the EKF's mechanical
    rows (i_q a known input) with its q_theta, q_omega, q_t_load and r_theta.
    """
    j = motor.j_rotor
    F = np.array([[1.0, dt, -dt * dt / (2 * j)], [0.0, 1.0, -dt / j], [0.0, 0.0, 1.0]])
    H = np.array([[1.0, 0.0, 0.0]])
    Q = np.diag([t.q_theta, t.q_omega, t.q_t_load])
    P = np.diag([1e-6, 1.0, 1.0])
    for _ in range(20000):
        P = F @ P @ F.T + Q
        S = H @ P @ H.T + t.r_theta
        K = P @ H.T / S
        P = (np.eye(3) - K @ H) @ P
    Pp = F @ P @ F.T + Q
    K = Pp @ H.T / (H @ Pp @ H.T + t.r_theta)
    closed = (np.eye(3) - K @ H) @ F
    z = np.linalg.eigvals(closed)
    return np.sort_complex(np.log(z.astype(complex)) / dt)


def test_load_observer_has_the_same_dynamics_on_any_motor_and_step(motor: MotorModel) -> None:
    sensors = SensorModel()
    ref = _mechanical_poles(motor, 25e-6,
                            design.design_ekf(motor, 25e-6, sensors, u_dc=48.0))
    heavy = dataclasses.replace(motor, j_rotor=3.4 * motor.j_rotor)
    coarse = dataclasses.replace(sensors, encoder_counts=4096)
    for m, dt, s in ((heavy, 25e-6, sensors), (motor, 50e-6, sensors), (motor, 25e-6, coarse)):
        poles = _mechanical_poles(m, dt, design.design_ekf(m, dt, s, u_dc=48.0))
        # the discretisation moves them a little (omega_o T = 0.08 at 25 us, 0.15 at 50 us)
        np.testing.assert_allclose(poles, ref, rtol=0.04)
    # and they scale with 1 / load_settling_s
    slow = _mechanical_poles(motor, 25e-6, design.design_ekf(motor, 25e-6, sensors, u_dc=48.0,
                                                             load_settling_s=3e-3))
    np.testing.assert_allclose(slow, ref * design.LOAD_SETTLING_S / 3e-3, rtol=0.04)
    omega_o = design.KAPPA / design.LOAD_SETTLING_S
    assert np.max(np.abs(ref)) == pytest.approx(2.0 * omega_o, rel=0.3)
    assert design.load_observer_frequency(
        motor, 25e-6, design.design_ekf(motor, 25e-6, sensors, u_dc=48.0)) == pytest.approx(
            omega_o)


def test_design_rejects_non_physical_input(motor: MotorModel) -> None:
    with pytest.raises(ValueError, match="load_settling_s"):
        design.design_ekf(motor, 25e-6, SensorModel(), u_dc=48.0, load_settling_s=0.0)


def test_load_variance_opens_by_the_j_error_at_the_ramps_corner(motor: MotorModel) -> None:
    """With ``j_uncertainty`` the predicted load variance grows, in the one step at which
    the reference's acceleration steps (0 -> 4500 rad/s^2 at 5 ms), by exactly
    ``(j_uncertainty J d_alpha)^2``; until then the filter is bit for bit the plain one."""
    from firmware_model import workspace as w
    from firmware_model.config import ControllerKind, FirmwareConfig
    from firmware_model.firmware import MpcFirmware
    from firmware_model.ramp import paper_moves
    from firmware_model.signals import Measurement
    from firmware_model.weights import WeightReading, paper_weights

    def firmware(j_uncertainty: float) -> MpcFirmware:
        return MpcFirmware(FirmwareConfig(
            kind=ControllerKind.MPC_POSITION, motor=motor, moves=paper_moves(),
            weights=paper_weights(WeightReading.ELECTRICAL, motor.p),
            ekf=dataclasses.replace(EkfTuning(), j_uncertainty=j_uncertainty)))

    plain, aware = firmware(0.0), firmware(0.25)
    jumps = []
    for k in range(240):
        meas = Measurement(counter=k, i_a_code=0, i_b_code=0, encoder_count=0)
        plain.step(meas)
        aware.step(meas)
        p44_plain = plain.kernel_state[0][w.P + 14]
        p44_aware = aware.kernel_state[0][w.P + 14]
        if p44_aware != p44_plain:
            jumps.append((k, p44_aware - p44_plain))
            break
    assert len(jumps) == 1
    k, jump = jumps[0]
    # the step whose command is optimised against the references at 5 ms (delay 0: it
    # acts over [4.975, 5.0] ms), the first to ask for the ramp's acceleration
    assert round((k + 1) * 25e-6, 6) == 0.005
    assert jump == pytest.approx((0.25 * motor.j_rotor * 4500.0) ** 2, rel=1e-9)
