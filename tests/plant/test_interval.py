"""The interval solution (hil.plant.interval) against a converged integration.

The gate sequences are the real closed loop's (the designed MPC on the paper motor); each
is replayed open loop on three plants started from the same state: the interval solution,
today's RK4 (<= 5 µs sub-steps) and the converged reference of ``converged.py`` (0.1 µs
RK4, rounding compensated). Every 5 µs sample is compared.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hil.config import BenchConfig
from hil.plant.inverter import vector_voltage
from hil.plant.motor import PmsmPlant
from hil.plant.params import Integrator, LoadProfile, PmsmParams, SafeState
from hil.runtime.offline import simulate
from tests.plant.converged import (
    WINDOW_START,
    closed_loop_window,
    converged_samples,
    cycle_text,
    max_errors,
    replay,
)
from tests.shipped import config_text

ROOT = Path(__file__).resolve().parents[2]
DESIGNED = ROOT / "bench_configs" / "paper_mpc_position_designed.toml"
TOL_I = 1e-8
"""A: the issue's bound (sensor noise 0.05 A, LSB 1/32 A: 6-7 orders below what the
firmware can see)."""
TOL_W = 1e-8
"""rad/s."""


def _config(text: str, tmp_path: Path) -> BenchConfig:
    path = tmp_path / "cycle.toml"
    path.write_text(text, encoding="utf-8")
    return BenchConfig.from_toml(path)


@pytest.mark.timeout(300)
@pytest.mark.parametrize("name", sorted(WINDOW_START))
def test_interval_solution_is_converged_over_the_issues_windows(name: str,
                                                                tmp_path: Path) -> None:
    """"ramp": 0-20 ms from rest through the ramp's start at 5 ms; "load": 50-70 ms at
    200 rad/s with the 0.4 N*m step at 60 ms."""
    config = _config(cycle_text(config_text(DESIGNED), name), tmp_path)
    start = WINDOW_START[name]
    window = closed_loop_window(config, start)
    if name == "load":
        assert abs(window[1][2] - 200.0) < 1.0
        assert window[2].steps == ((pytest.approx(0.01), 0.4),)
    motor, period = config.motor, config.control_period
    ref = converged_samples(motor, window, period)
    e_i, e_w = max_errors(replay(motor, window, period), ref)
    r_i, r_w = max_errors(replay(motor, window, period, integrator=Integrator.RK4), ref)
    print(f"\n{name}: interval solution {e_i:.2e} A {e_w:.2e} rad/s; "
          f"RK4 5 µs {r_i:.2e} A {r_w:.2e} rad/s")
    assert np.max(np.abs(ref[:, 2])) > 5.0  # currents really flow
    assert e_i <= TOL_I
    assert e_w <= TOL_W


def test_salient_motor_takes_the_interval_solution_and_is_converged() -> None:
    """L_q = 1.5 L_d (reluctance torque): the series carries the i_d * i_q product (the
    reference: the product's RK4 on 0.1 µs sub-steps, whose rounding stays ~1e-10 A here)."""
    motor = PmsmParams(r_s=0.12, l_d=0.3e-3, l_q=0.45e-3, psi_p=0.07 / 7.5, p=5,
                       j_rotor=5.88e-4, b_visc=1e-4)
    rng = np.random.default_rng(3)
    vectors = [int(v) for v in rng.choice([0, 1, 3, 7, 4, 6], size=400)]
    load = LoadProfile(steps=((0.004, 0.3),), ramps=((0.006, 0.009, -0.2),))
    window = (vectors, (-2.0, 4.0, 150.0, 0.4), load)
    ref = replay(motor, window, 25e-6, integrator=Integrator.RK4, h_max=0.1e-6)
    pmsm = PmsmPlant(motor, load)
    pmsm.reset(i_d=-2.0, i_q=4.0, omega=150.0, theta=0.4)
    for k, vector in enumerate(vectors):
        pmsm.advance(*vector_voltage(vector, 48.0), (k + 1) * 25e-6)
    assert pmsm.intervals == {"closed_form": 400, "integrator": 0}
    e_i, e_w = max_errors(pmsm.drain_samples(), ref)
    assert e_i <= TOL_I
    assert e_w <= TOL_W


def test_rk4_selected_is_todays_integrator_bit_for_bit() -> None:
    """``Integrator.RK4`` is the RK4 path whatever the interval (the reference path)."""
    from hil.plant.pmsm import advance_rk4

    motor = PmsmParams(r_s=0.12, l_d=0.33e-3, l_q=0.33e-3, psi_p=0.07 / 7.5, p=5,
                       j_rotor=5.88e-4, b_visc=1e-4)
    a = PmsmPlant(motor, LoadProfile(), integrator=Integrator.RK4)
    b = PmsmPlant(motor, LoadProfile())
    a.reset(omega=100.0)
    b.reset(omega=100.0)
    for k in range(40):
        u = vector_voltage((k * 3) % 8, 48.0)
        a.advance(*u, (k + 1) * 25e-6)
        b.reserve_samples(8)
        advance_rk4(b.f, b.n, b.sample_table, u[0], u[1], (k + 1) * 25e-6)
    assert a.intervals == {"closed_form": 0, "integrator": 40}
    assert np.array_equal(a.drain_samples(), b.drain_samples())


def test_the_interval_solution_moves_the_metrics_by_less_than_3_digits(tmp_path: Path) -> None:
    """A 30 ms cut of the paper cycle, both paths: every metric within 1e-3 relative (the
    shipped configs' table is in docs/results/plant_step.md)."""
    from hil.report.metrics import compute_metrics

    config = _config(config_text(DESIGNED).replace("duration = 0.35", "duration = 0.03"),
                     tmp_path)
    figures = {}
    for integrator in Integrator:
        c = replace(config, integrator=integrator)
        r = simulate(c)
        figures[integrator] = compute_metrics(c, r.plant, r.samples, r.firmware,
                                              r.loop_wall_s, plant_intervals=r.plant_intervals)
    new, old = figures[Integrator.CLOSED_FORM], figures[Integrator.RK4]
    assert new["plant_intervals"] == {"closed_form": config.steps, "integrator": 0}
    assert old["plant_intervals"] == {"closed_form": 0, "integrator": config.steps}
    for key in ("position_error_rms_rad", "position_error_max_rad", "speed_error_rms_rad_s",
                "id_rms_a", "current_peak_a", "switching_frequency_hz"):
        assert new[key] == pytest.approx(old[key], rel=1e-3), key


@pytest.mark.parametrize("safe", [SafeState.ASC, SafeState.FREEWHEEL])
def test_a_trip_inside_an_interval_is_integrated_again_by_rk4(safe: SafeState) -> None:
    """Vector 100 at standstill drives i_a up ~2.4 A per period (no torque on the d axis):
    the 20 A trip falls inside the 9th period. That interval is rolled back and integrated
    by RK4, which latches at the same 5 µs checkpoint as the RK4 path; the active short
    circuit after it is a constant voltage again (interval solution), the freewheel's diodes
    are the power stage's integrator."""
    from firmware_model.signals import GateCommand
    from hil.plant.emulator import PlantEmulator
    from hil.plant.params import InverterParams, SafetyParams, SensorParams

    motor = PmsmParams(r_s=0.12, l_d=0.33e-3, l_q=0.33e-3, psi_p=0.07 / 7.5, p=5,
                       j_rotor=5.88e-4, b_visc=1e-4)

    def run(integrator: Integrator) -> PlantEmulator:
        emulator = PlantEmulator(motor, InverterParams(u_dc=48.0),
                                 SensorParams(current_noise_std=0.0), LoadProfile(),
                                 control_period=25e-6, pwm=False, actuation_delay_steps=0,
                                 rng=np.random.default_rng(1),
                                 safety=SafetyParams(safe_state=safe, i_trip=20.0),
                                 integrator=integrator)
        emulator.start()
        for _ in range(20):
            emulator.step(GateCommand(counter=0, vector=4))
        return emulator

    new, old = run(Integrator.CLOSED_FORM), run(Integrator.RK4)
    assert old.latch_step == 8
    assert new.latch_step == old.latch_step
    assert new.latch_time == old.latch_time
    assert 8 * 25e-6 < new.latch_time < 9 * 25e-6
    # 8 periods by the series, the 9th by RK4 up to the trip, then the safe state's rest
    # of it and 11 periods more
    after = 1 + 11
    if safe is SafeState.ASC:
        assert new.intervals == {"closed_form": 8 + after, "integrator": 1}
    else:
        assert new.intervals == {"closed_form": 8, "integrator": 1 + after}
    assert old.intervals == {"closed_form": 0, "integrator": 9 + after}
