"""The safe state is physics: over-current / over-speed trips, ASC, freewheel, the rectifier.

Each test checks the true states against the analytic solution of the circuit the
power stage forms (docs/design/spec.md §1 dq model; star connection, ideal switches and diodes).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import pytest
from rig import MOTOR, T_S, ideal_emulator

from firmware_model.signals import GateCommand
from hil.plant.params import (
    LatchCause,
    LoadProfile,
    PmsmParams,
    SafeState,
    SafetyParams,
)
from hil.plant.stage import LEG_OFF, advance_stage

if TYPE_CHECKING:
    from hil.plant.emulator import PlantEmulator
    from hil.plant.motor import PmsmPlant

U_DC = 48.0
H_MAX = 5e-6
TAU = MOTOR.l_d / MOTOR.r_s
"""Electrical time constant L/R = 2.75 ms."""
I_INF = 2.0 * U_DC / (3.0 * MOTOR.r_s)
"""d-axis current an active vector drives at standstill in the limit, 266.7 A."""
RK4_ATOL = 1e-9
"""A: RK4 at 5 µs on a 2.75 ms exponential errs by ~(h/tau)^5/120 * i = 1e-15 A per step;
1e-9 A leaves room for the trip-time rounding of the analytic reference only."""


def _emulator(safe_state: SafeState, *, i_trip: float = 30.0, omega_trip: float = math.inf,
              u_dc: float = U_DC, motor: PmsmParams = MOTOR) -> PlantEmulator:
    return ideal_emulator(motor=motor, u_dc=u_dc, safety=SafetyParams(
        safe_state=safe_state, i_trip=i_trip, omega_trip=omega_trip))


def _hold_vector_4(emu: PlantEmulator, steps: int) -> None:
    """Vector 100 from standstill at theta = 0: current along the d axis (phase a), no
    torque, so the rotor stays at rest and the circuit is a plain RL one."""
    emu.start()
    for _ in range(steps):
        emu.step(GateCommand(counter=0, vector=4))


def _crossing_time(i_trip: float) -> float:
    """When i_d = I_INF (1 - exp(-t/tau)) reaches i_trip (s)."""
    return -TAU * math.log(1.0 - i_trip / I_INF)


def test_held_active_vector_reaches_44_a_without_protection() -> None:
    """The issue's case: vector 100 held 20 ticks from standstill, no trip configured."""
    emu = _emulator(SafeState.ASC, i_trip=math.inf)
    _hold_vector_4(emu, 20)
    i_d = emu.plant.state.i_d
    assert i_d == pytest.approx(I_INF * (1.0 - math.exp(-20 * T_S / TAU)), abs=RK4_ATOL)
    assert i_d > 44.0
    assert not emu.latched


@pytest.mark.parametrize("i_trip", [30.0, 40.0])
def test_over_current_trips_within_one_period_then_asc_decays_as_rl(i_trip: float) -> None:
    emu = _emulator(SafeState.ASC, i_trip=i_trip)
    _hold_vector_4(emu, 60)
    assert emu.latch_cause == LatchCause.OVER_CURRENT
    t_trip = emu.latch_time
    assert t_trip is not None
    # detection: on the first integration sub-step past the crossing (<= 5 µs < T_s)
    t_cross = _crossing_time(i_trip)
    assert t_cross <= t_trip <= t_cross + H_MAX + 1e-12
    assert t_trip - t_cross < T_S
    s = emu.plant.samples
    t = np.asarray(s.t)
    i_d = np.asarray(s.i_d)
    before = t <= t_trip + 1e-12
    np.testing.assert_allclose(i_d[before], I_INF * (1.0 - np.exp(-t[before] / TAU)),
                               rtol=0, atol=RK4_ATOL)
    # reaction: the short circuit at standstill is an RL circuit, i0 exp(-(t - t_trip) R / L)
    i0 = float(i_d[before][-1])
    assert i0 > i_trip
    after = ~before
    np.testing.assert_allclose(i_d[after], i0 * np.exp(-(t[after] - t_trip) / TAU),
                               rtol=0, atol=RK4_ATOL)
    assert np.all(np.asarray(s.i_q) == 0.0)
    assert np.all(np.asarray(s.omega) == 0.0)
    # the latch is in the trace from the step after the trip, and the commands are ignored
    log = emu.log
    k_trip = emu.latch_step
    assert k_trip is not None
    assert k_trip * T_S < t_trip <= (k_trip + 1) * T_S + 1e-15  # tripped inside step k_trip
    assert np.all(log.latch[: k_trip + 1] == 0)
    assert np.all(log.latch[k_trip + 1:] == int(LatchCause.OVER_CURRENT))


def test_over_current_trip_to_freewheel_decays_through_the_diodes_to_zero() -> None:
    """Freewheel at standstill from i_a = i0, i_b = i_c = -i0/2: phase a conducts through
    its lower diode (0 V), b and c through their upper ones (u_dc): the stage applies
    vector 011 against the current, L di_d/dt = -2/3 u_dc - R i_d, so

        i_d(t) = (i0 + I_inf) exp(-(t - t_trip)/tau) - I_inf,   I_inf = 2 u_dc / (3 R),

    until the three currents reach zero together at t_trip + tau ln(1 + i0 / I_inf),
    after which the diodes block and every current is exactly zero."""
    emu = _emulator(SafeState.FREEWHEEL, i_trip=30.0)
    _hold_vector_4(emu, 60)
    assert emu.latch_cause == LatchCause.OVER_CURRENT
    t_trip = emu.latch_time
    assert t_trip is not None
    s = emu.plant.samples
    t = np.asarray(s.t)
    i_d = np.asarray(s.i_d)
    i0 = float(i_d[t <= t_trip + 1e-12][-1])
    t_zero = t_trip + TAU * math.log(1.0 + i0 / I_INF)
    decaying = (t > t_trip + 1e-12) & (t < t_zero - 1e-12)
    assert decaying.sum() > 20
    np.testing.assert_allclose(i_d[decaying],
                               (i0 + I_INF) * np.exp(-(t[decaying] - t_trip) / TAU) - I_INF,
                               rtol=0, atol=RK4_ATOL)
    # the current reaches zero in finite time and stays exactly there
    assert t_zero - t_trip < 0.5e-3  # ~0.3 ms: 10x faster than the RL decay of the ASC
    assert np.all(i_d[t > t_zero + 1e-12] == 0.0)
    assert np.all(np.asarray(s.i_q)[t > t_zero + 1e-12] == 0.0)
    log = emu.log
    late = np.asarray(log.t) > t_zero
    for phase in (log.i_a, log.i_b, log.i_c):
        assert np.all(np.asarray(phase)[late] == 0.0)
    # no diode current ever reverses: a stays >= 0, b and c stay <= 0
    assert np.all(np.asarray(log.i_a) >= 0.0)
    assert np.all(np.asarray(log.i_b) <= 0.0)
    assert np.all(np.asarray(log.i_c) <= 0.0)


def _spinning_freewheel(u_dc: float, omega: float, duration: float) -> PmsmPlant:
    """A rotor held at constant speed (huge inertia), inverter disabled from t = 0."""
    heavy = PmsmParams(r_s=MOTOR.r_s, l_d=MOTOR.l_d, l_q=MOTOR.l_q, psi_p=MOTOR.psi_p,
                       p=MOTOR.p, j_rotor=1e9, b_visc=0.0)
    emu = _emulator(SafeState.FREEWHEEL, i_trip=math.inf, u_dc=u_dc, motor=heavy)
    plant = emu.plant
    plant.reset(omega=omega)
    plant.reserve_samples(int(duration / plant.sample_dt) + 2)
    advance_stage(plant.f, plant.n, plant.sample_table, LEG_OFF, LEG_OFF, LEG_OFF, duration)
    return plant


def test_freewheel_below_the_line_back_emf_rectifies_and_brakes() -> None:
    """Line back-EMF amplitude sqrt(3) p omega psi_p = 16.2 V at 200 rad/s: with
    u_dc = 10 V the diodes conduct (uncontrolled rectification) and the machine brakes;
    with u_dc = 20 V no current ever flows."""
    omega = 200.0
    line_emf = math.sqrt(3.0) * MOTOR.p * omega * MOTOR.psi_p
    assert 10.0 < line_emf < 20.0
    blocked = _spinning_freewheel(20.0, omega, 4e-3)
    assert np.all(np.asarray(blocked.samples.i_d) == 0.0)
    assert np.all(np.asarray(blocked.samples.i_q) == 0.0)

    duration = 8e-3
    plant = _spinning_freewheel(10.0, omega, duration)
    s = plant.samples
    t = np.asarray(s.t)
    i_d, i_q = np.asarray(s.i_d), np.asarray(s.i_q)
    torque = 1.5 * MOTOR.p * MOTOR.psi_p * i_q
    steady = t > 4e-3  # after a few electrical periods (1 / (p omega / 2 pi) = 6.3 ms)
    assert np.max(np.hypot(i_d, i_q)) > 1.0
    assert np.mean(torque[steady]) < -0.01  # braking
    # power balance: the shaft power goes into the copper and into the DC link, which
    # takes u_dc times the current of the phases conducting through upper diodes
    th_el = MOTOR.p * np.asarray(s.theta)
    i_alpha = i_d * np.cos(th_el) - i_q * np.sin(th_el)
    i_beta = i_d * np.sin(th_el) + i_q * np.cos(th_el)
    i_a = i_alpha
    i_b = -0.5 * i_alpha + 0.5 * math.sqrt(3.0) * i_beta
    i_c = -i_a - i_b
    i_dc = np.maximum(-i_a, 0.0) + np.maximum(-i_b, 0.0) + np.maximum(-i_c, 0.0)

    def integral(y: np.ndarray) -> float:
        return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))

    e_shaft = integral(-torque * omega)
    e_cu = integral(1.5 * MOTOR.r_s * (i_d**2 + i_q**2))
    e_dc = integral(10.0 * i_dc)
    e_mag = 0.75 * MOTOR.l_d * (i_d[-1] ** 2 + i_q[-1] ** 2)
    assert e_dc > 0.1 * e_shaft  # the link really takes energy
    # trapezoid over 5 µs samples of currents with kinks at the diode events: 1e-3
    assert e_shaft == pytest.approx(e_cu + e_dc + e_mag, rel=2e-3)


def test_disable_request_latches_and_reset_clears_it() -> None:
    emu = _emulator(SafeState.ASC, i_trip=math.inf)
    emu.start()
    for _ in range(8):
        emu.step(GateCommand(counter=0, vector=4))
    i_before = emu.plant.state.i_d
    emu.step(GateCommand(counter=0, vector=4, enable=False))
    assert emu.latch_cause == LatchCause.DISABLE
    assert emu.latch_time == pytest.approx(8 * T_S, abs=1e-15)
    for _ in range(4):  # enabled commands do not unlatch
        emu.step(GateCommand(counter=0, vector=4))
    assert emu.latched
    assert emu.plant.state.i_d == pytest.approx(i_before * math.exp(-5 * T_S / TAU),
                                                abs=RK4_ATOL)
    emu.reset_latch()
    emu.step(GateCommand(counter=0, vector=4))
    assert not emu.latched
    assert emu.plant.state.i_d > emu.log.i_d[-1]
    assert emu.log.latch.tolist() == [0] * 8 + [int(LatchCause.DISABLE)] * 5 + [0]


def test_a_bench_enable_releases_a_disable_latch_but_never_a_trip() -> None:
    """A disabled drive sends enable = 0 (latched as DISABLE); once the bench enables it
    (arm_release) its first enabled command releases that latch, and nothing else does."""
    emu = _emulator(SafeState.ASC, i_trip=math.inf)
    emu.start()
    for _ in range(4):
        emu.step(GateCommand(counter=0, vector=4))
    emu.step(GateCommand(counter=0, vector=4, enable=False))
    assert emu.latch_cause == LatchCause.DISABLE
    emu.arm_release()
    emu.step(GateCommand(counter=0, vector=4, enable=False))  # still disabled: stays latched
    assert emu.latch_cause == LatchCause.DISABLE
    emu.step(GateCommand(counter=0, vector=4))  # the re-enabled drive's first command
    assert not emu.latched
    assert emu.latch_time is None
    emu.step(GateCommand(counter=0, vector=4, enable=False))  # disabled again: latched, and
    for _ in range(3):  # without another bench enable the drive alone cannot release it
        emu.step(GateCommand(counter=0, vector=4))
    assert emu.latch_cause == LatchCause.DISABLE
    emu.latch(LatchCause.WATCHDOG)  # a trip on top: an enable never releases it
    emu.arm_release()
    emu.step(GateCommand(counter=0, vector=4))
    assert emu.latch_cause == LatchCause.DISABLE | LatchCause.WATCHDOG
    assert emu.log.latch.tolist()[:7] == [0] * 4 + [int(LatchCause.DISABLE)] * 2 + [0]


def test_over_speed_trips_within_one_period() -> None:
    """An active load of -2 N*m accelerates the rotor at 3401 rad/s^2 (no current under
    the short circuit... until it spins): the trip at 5 rad/s latches within one period."""
    emu = ideal_emulator(u_dc=U_DC, load=LoadProfile(t_load_initial=-2.0),
                         safety=SafetyParams(safe_state=SafeState.FREEWHEEL, omega_trip=5.0))
    emu.start()
    for _ in range(120):
        emu.step(GateCommand(counter=0, vector=0))
    assert emu.latch_cause == LatchCause.OVER_SPEED
    s = emu.plant.samples
    t_cross = float(np.asarray(s.t)[np.argmax(np.abs(np.asarray(s.omega)) > 5.0)])
    t_trip = emu.latch_time
    assert t_trip is not None
    assert t_trip == pytest.approx(t_cross, abs=1e-12)  # the first sub-step past 5 rad/s
    # freewheel at low speed: the 0.5 mA the zero vector let the EMF drive dies out
    # through the diodes within a sample, then the diodes block
    t = np.asarray(s.t)
    assert np.all(np.asarray(s.i_d)[t > t_trip + 2 * H_MAX] == 0.0)
    assert np.all(np.asarray(s.i_q)[t > t_trip + 2 * H_MAX] == 0.0)


def test_safe_tick_applies_the_safe_state_for_one_period_without_latching() -> None:
    """``missed_command = "safe"``: one period of freewheel, then the commands act again."""
    emu = _emulator(SafeState.FREEWHEEL, i_trip=math.inf)
    _hold_vector_4(emu, 8)
    i0 = emu.plant.state.i_d
    emu.step(GateCommand(counter=0, vector=4), safe_tick=True)
    assert not emu.latched
    # one period through the diodes at standstill (vector 011 against the current)
    want = (i0 + I_INF) * math.exp(-T_S / TAU) - I_INF
    assert emu.plant.state.i_d == pytest.approx(want, abs=RK4_ATOL)
    emu.step(GateCommand(counter=0, vector=4))
    assert emu.plant.state.i_d == pytest.approx(
        I_INF - (I_INF - want) * math.exp(-T_S / TAU), abs=RK4_ATOL)
    assert emu.log.latch.tolist() == [0] * 10
