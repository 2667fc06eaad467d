"""Invariants of the plant integrator (analytic solutions, energy, convergence)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pwm_reference import pwm_segments

from hil.plant.inverter import vector_voltage
from hil.plant.motor import PmsmPlant
from hil.plant.params import LoadProfile, PmsmParams

MOTOR = PmsmParams(r_s=0.12, l_d=0.33e-3, l_q=0.33e-3, psi_p=0.07 / 7.5, p=5,
                   j_rotor=5.88e-4, b_visc=1e-4)


def test_locked_d_axis_voltage_follows_rl_exponential() -> None:
    """u along the d axis at theta = 0 gives no torque: i_d(t) = u/R (1 - exp(-t R/L))."""
    plant = PmsmPlant(MOTOR, LoadProfile(), sample_dt=25e-6)
    u = 2.0
    plant.advance(u, 0.0, 10e-3)
    t = np.asarray(plant.samples.t)
    expected = u / MOTOR.r_s * (1.0 - np.exp(-t * MOTOR.r_s / MOTOR.l_d))
    np.testing.assert_allclose(plant.samples.i_d, expected, rtol=0, atol=1e-9)
    assert max(abs(v) for v in plant.samples.i_q) < 1e-12
    assert max(abs(v) for v in plant.samples.omega) < 1e-12


def test_steady_state_under_constant_voltage_is_the_analytic_one() -> None:
    """After many time constants: i_d = u/R exactly, rotor at rest."""
    plant = PmsmPlant(MOTOR, LoadProfile(), sample_dt=1e-3)
    plant.advance(1.2, 0.0, 0.05)
    assert plant.state.i_d == pytest.approx(1.2 / MOTOR.r_s, abs=1e-6)
    assert plant.state.i_q == pytest.approx(0.0, abs=1e-12)


def test_constant_speed_steady_state_matches_phasor_solution() -> None:
    """With a huge inertia the rotor turns at constant speed; shorting the stator (zero
    vector) settles to the analytic short-circuit current of the dq equations."""
    heavy = PmsmParams(r_s=MOTOR.r_s, l_d=MOTOR.l_d, l_q=MOTOR.l_q, psi_p=MOTOR.psi_p,
                       p=MOTOR.p, j_rotor=1e9, b_visc=0.0)
    omega = 100.0
    plant = PmsmPlant(heavy, LoadProfile(), sample_dt=1e-3)
    plant.reset(omega=omega)
    plant.advance(0.0, 0.0, 0.05)
    we = heavy.p * omega
    # 0 = -R i_d + we L i_q ; 0 = -R i_q - we L i_d - we psi
    det = heavy.r_s**2 + (we * heavy.l_d) ** 2
    i_d = -we**2 * heavy.l_q * heavy.psi_p / det
    i_q = -heavy.r_s * we * heavy.psi_p / det
    assert plant.state.i_d == pytest.approx(i_d, abs=1e-6)
    assert plant.state.i_q == pytest.approx(i_q, abs=1e-6)


def test_power_balance_to_integration_accuracy() -> None:
    """Electrical input = copper loss + mechanical power + d(stored energy)/dt."""
    load = LoadProfile(t_load_initial=0.05, steps=((2e-3, 0.2),))
    plant = PmsmPlant(MOTOR, load, sample_dt=1e-6)
    rng = np.random.default_rng(3)
    n_seg, sub = 200, 25
    voltages = []
    for k in range(n_seg):
        ua, ub = vector_voltage(int(rng.integers(0, 8)), 48.0)
        plant.advance(ua, ub, (k + 1) * 25e-6)
        voltages.append((ua, ub))
    s = plant.samples
    t = np.asarray(s.t)
    i_d, i_q, w, th, tl = (np.asarray(v) for v in (s.i_d, s.i_q, s.omega, s.theta, s.t_load))
    assert t.size == n_seg * sub + 1
    e_in = e_cu = e_mech = 0.0
    for k, (ua, ub) in enumerate(voltages):
        sl = slice(k * sub, (k + 1) * sub + 1)
        th_el = MOTOR.p * th[sl]
        u_d = ua * np.cos(th_el) + ub * np.sin(th_el)
        u_q = -ua * np.sin(th_el) + ub * np.cos(th_el)
        dt = np.diff(t[sl])

        def trapz(y: np.ndarray, dt: np.ndarray = dt) -> float:
            return float(np.sum(0.5 * (y[1:] + y[:-1]) * dt))

        e_in += trapz(1.5 * (u_d * i_d[sl] + u_q * i_q[sl]))
        e_cu += trapz(1.5 * MOTOR.r_s * (i_d[sl] ** 2 + i_q[sl] ** 2))
        # the load torque is constant inside a segment except at its step: use the left value
        tl_seg = np.full(th_el.size, tl[k * sub])
        e_mech += trapz(MOTOR.b_visc * w[sl] ** 2 + tl_seg * w[sl])
    e_mag = 0.75 * (MOTOR.l_d * i_d**2 + MOTOR.l_q * i_q**2)
    e_kin = 0.5 * MOTOR.j_rotor * w**2
    stored = (e_mag[-1] - e_mag[0]) + (e_kin[-1] - e_kin[0])
    assert e_in > 0.01  # something happened
    assert abs(e_in - (e_cu + e_mech + stored)) < 1e-4 * e_in


def _reference_alpha_beta_rk4(
    motor: PmsmParams, omega0: float, vectors: list[int], period: float, h: float
) -> tuple[np.ndarray, np.ndarray]:
    """Independent reference: RK4 in the stator (alpha-beta) frame with step h."""
    psi, p, r, ll, j, b = motor.psi_p, motor.p, motor.r_s, motor.l_d, motor.j_rotor, motor.b_visc

    def f(x: np.ndarray, ua: float, ub: float) -> np.ndarray:
        ia, ib, w, th = x
        we = p * w
        ea, eb = -we * psi * math.sin(p * th), we * psi * math.cos(p * th)
        torque = 1.5 * p * psi * (ib * math.cos(p * th) - ia * math.sin(p * th))
        return np.array([(ua - r * ia - ea) / ll, (ub - r * ib - eb) / ll,
                         (torque - b * w) / j, w])

    x = np.array([0.0, 0.0, omega0, 0.0])
    n_sub = round(period / h)
    out_d, out_q = [], []
    for vec in vectors:
        ua, ub = vector_voltage(vec, 48.0)
        for _ in range(n_sub):
            k1 = f(x, ua, ub)
            k2 = f(x + 0.5 * h * k1, ua, ub)
            k3 = f(x + 0.5 * h * k2, ua, ub)
            k4 = f(x + h * k3, ua, ub)
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        c, s = math.cos(p * x[3]), math.sin(p * x[3])
        out_d.append(x[0] * c + x[1] * s)
        out_q.append(-x[0] * s + x[1] * c)
    return np.asarray(out_d), np.asarray(out_q)


@pytest.mark.slow
def test_plant_agrees_with_fine_rk4_over_20_ms_at_200_rad_s() -> None:
    """Open-loop replay of 800 vectors at 200 rad/s: within 1e-6 A of a 0.1 µs RK4."""
    rng = np.random.default_rng(11)
    period = 25e-6
    vectors = [int(v) for v in rng.integers(0, 8, size=800)]
    plant = PmsmPlant(MOTOR, LoadProfile(), sample_dt=period)
    plant.reset(omega=200.0)
    got_d, got_q = [], []
    for k, vec in enumerate(vectors):
        plant.advance(*vector_voltage(vec, 48.0), (k + 1) * period)
        got_d.append(plant.state.i_d)
        got_q.append(plant.state.i_q)
    ref_d, ref_q = _reference_alpha_beta_rk4(MOTOR, 200.0, vectors, period, 0.1e-6)
    assert float(np.max(np.abs(np.hypot(ref_d, ref_q)))) > 5.0  # currents really flow
    np.testing.assert_allclose(got_d, ref_d, rtol=0, atol=1e-6)
    np.testing.assert_allclose(got_q, ref_q, rtol=0, atol=1e-6)


def test_pwm_segments_cover_the_period_and_average_the_duties() -> None:
    period = 100e-6
    duties = (0.8, 0.35, 0.1)
    segments = pwm_segments(*duties, period)
    assert sum(d for d, _ in segments) == pytest.approx(period, abs=1e-15)
    assert segments[0][1] == 0  # starts in 000
    assert segments[-1][1] == 0  # and ends in 000
    for bit, duty in zip((4, 2, 1), duties, strict=True):
        on_time = sum(d for d, v in segments if v & bit)
        assert on_time == pytest.approx(duty * period, abs=1e-15)


def test_load_step_is_applied_at_its_instant() -> None:
    load = LoadProfile(t_load_initial=0.0, steps=((1e-3, 0.5),))
    plant = PmsmPlant(MOTOR, load, sample_dt=0.1e-3)
    plant.advance(0.0, 0.0, 1.2e-3)
    s = plant.samples
    assert all(w == 0.0 for t, w in zip(s.t, s.omega, strict=True) if t <= 1e-3 + 1e-12)
    assert s.t_load[10] == 0.5
    assert s.t_load[9] == 0.0
    # just after the step the rotor accelerates at -T/J (braking currents still tiny)
    assert s.omega[11] == pytest.approx(-0.5 / MOTOR.j_rotor * 1e-4, rel=1e-3)
