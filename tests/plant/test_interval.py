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
from hil.plant.params import Integrator, LoadProfile, PmsmParams
from hil.plant.pmsm import PmsmPlant
from hil.runtime.offline import simulate
from tests.plant.converged import converged_samples
from tests.shipped import config_text

ROOT = Path(__file__).resolve().parents[2]
DESIGNED = ROOT / "bench_configs" / "paper_mpc_position_designed.toml"
WINDOW = 0.02
"""Each replay covers 20 ms (800 control periods)."""
TOL_I = 1e-8
"""A: the issue's bound (sensor noise 0.05 A, LSB 1/32 A: 6-7 orders below what the
firmware can see)."""
TOL_W = 1e-8
"""rad/s."""


def _closed_loop(text: str, tmp_path: Path) -> BenchConfig:
    path = tmp_path / "cycle.toml"
    path.write_text(text, encoding="utf-8")
    return BenchConfig.from_toml(path)


def _window(config: BenchConfig, start: float) -> tuple[list[int], tuple[float, ...],
                                                          LoadProfile]:
    """The gate vectors of ``[start, start + WINDOW]`` of the closed loop, the plant's
    state at ``start`` (i_d, i_q, omega, theta) and the load profile from there."""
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


def _replay(motor: PmsmParams, vectors: list[int], state: tuple[float, ...],
            load: LoadProfile, period: float, **plant: object) -> np.ndarray:
    """The 5 µs samples (t, i_d, i_q, omega, theta, t_load) of the replay."""
    pmsm = PmsmPlant(motor, load, **plant)  # type: ignore[arg-type]
    i_d, i_q, omega, theta = state
    pmsm.reset(i_d=i_d, i_q=i_q, omega=omega, theta=theta)
    for k, vector in enumerate(vectors):
        pmsm.advance(*vector_voltage(vector, 48.0), (k + 1) * period)
    return pmsm.drain_samples()


def _errors(got: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    assert got.shape == ref.shape
    assert np.array_equal(got[:, 0], ref[:, 0])  # the same 5 µs instants
    e_i = float(np.max(np.abs(got[:, 1:3] - ref[:, 1:3])))
    e_w = float(np.max(np.abs(got[:, 3] - ref[:, 3])))
    return e_i, e_w


def _check(config: BenchConfig, start: float,
           window: tuple[list[int], tuple[float, ...], LoadProfile]) -> None:
    vectors, state, load = window
    motor, period = config.motor, config.control_period
    ref = converged_samples(motor, vectors, state, load, period)
    closed = _replay(motor, vectors, state, load, period)
    rk4 = _replay(motor, vectors, state, load, period, integrator=Integrator.RK4)
    e_i, e_w = _errors(closed, ref)
    r_i, r_w = _errors(rk4, ref)
    print(f"\nwindow from {start * 1e3:g} ms: interval solution {e_i:.2e} A {e_w:.2e} rad/s; "
          f"RK4 5 µs {r_i:.2e} A {r_w:.2e} rad/s")
    assert np.max(np.abs(ref[:, 2])) > 5.0  # currents really flow
    assert e_i <= TOL_I
    assert e_w <= TOL_W
    assert e_i < r_i  # the comparison can tell the two apart


@pytest.mark.timeout(300)
def test_interval_solution_is_converged_from_rest_through_the_ramp_start(
        tmp_path: Path) -> None:
    """0-20 ms of the paper cycle: standstill, then the 4500 rad/s^2 ramp from 5 ms."""
    config = _closed_loop(config_text(DESIGNED).replace("duration = 0.35", "duration = 0.02"),
                          tmp_path)
    _check(config, 0.0, _window(config, 0.0))


@pytest.mark.timeout(300)
def test_interval_solution_is_converged_at_200_rad_s_through_the_load_step(
        tmp_path: Path) -> None:
    """50-70 ms at 200 rad/s (ramp from 0 s, done at 44.4 ms), the 0.4 N*m step at 60 ms."""
    text = config_text(DESIGNED)
    for old, new in (("duration = 0.35", "duration = 0.07"),
                     ("load_steps = [[0.15, 0.4], [0.30, 0.2]]", "load_steps = [[0.06, 0.4]]"),
                     ("start = 0.005\nomega_target = 200.0", "start = 0.0\nomega_target = 200.0")):
        assert old in text
        text = text.replace(old, new)
    config = _closed_loop(text, tmp_path)
    window = _window(config, 0.05)
    assert abs(window[1][2] - 200.0) < 1.0
    assert window[2].steps == ((pytest.approx(0.01), 0.4),)
    _check(config, 0.05, window)


def test_salient_motor_takes_the_interval_solution_and_is_converged() -> None:
    """L_q = 1.5 L_d (reluctance torque): the series carries the i_d * i_q product (the
    reference: the product's RK4 on 0.1 µs sub-steps, whose rounding stays ~1e-10 A here)."""
    motor = PmsmParams(r_s=0.12, l_d=0.3e-3, l_q=0.45e-3, psi_p=0.07 / 7.5, p=5,
                       j_rotor=5.88e-4, b_visc=1e-4)
    rng = np.random.default_rng(3)
    vectors = [int(v) for v in rng.choice([0, 1, 3, 7, 4, 6], size=400)]
    state = (-2.0, 4.0, 150.0, 0.4)
    load = LoadProfile(steps=((0.004, 0.3),), ramps=((0.006, 0.009, -0.2),))
    ref = _replay(motor, vectors, state, load, 25e-6, integrator=Integrator.RK4, h_max=0.1e-6)
    pmsm = PmsmPlant(motor, load)
    pmsm.reset(i_d=state[0], i_q=state[1], omega=state[2], theta=state[3])
    for k, vector in enumerate(vectors):
        pmsm.advance(*vector_voltage(vector, 48.0), (k + 1) * 25e-6)
    assert pmsm.intervals == {"closed_form": 400, "integrator": 0}
    e_i, e_w = _errors(pmsm.drain_samples(), ref)
    assert e_i <= TOL_I
    assert e_w <= TOL_W


def test_rk4_selected_is_todays_integrator_bit_for_bit() -> None:
    """``Integrator.RK4`` is the RK4 path whatever the interval (the reference path)."""
    motor = PmsmParams(r_s=0.12, l_d=0.33e-3, l_q=0.33e-3, psi_p=0.07 / 7.5, p=5,
                       j_rotor=5.88e-4, b_visc=1e-4)
    from hil.plant.pmsm import advance_rk4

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

    config = _closed_loop(config_text(DESIGNED).replace("duration = 0.35", "duration = 0.03"),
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
