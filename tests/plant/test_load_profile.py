"""Load profiles with ramps and tables (``LoadProfile.ramps``, ``table_profile``): the
profile's own values, the plant's evaluation of it (per step and per 5 µs sample), and the
mechanics under a ramp against the analytic solution."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import pytest
from rig import T_S, ideal_emulator
from twins import assert_columns_equal

from firmware_model.signals import GateCommand
from hil.plant.params import (
    LoadProfile,
    PmsmParams,
    SafeState,
    SafetyParams,
    table_profile,
)

if TYPE_CHECKING:
    from hil.plant.emulator import PlantEmulator

MOTOR = PmsmParams(r_s=0.12, l_d=0.33e-3, l_q=0.33e-3, psi_p=0.07 / 7.5, p=5,
                   j_rotor=5.88e-4, b_visc=0.0)
"""The test motor without viscous friction (the ramp's analytic solution)."""


def test_profile_values_of_steps_ramps_and_tables() -> None:
    load = LoadProfile(t_load_initial=0.1, steps=((0.001, 0.4), (0.004, -0.2)),
                       ramps=((0.002, 0.003, 0.0), (0.003, 0.004, 0.6)))
    # 0.1 until 1 ms, 0.4 until 2 ms, linear to 0 at 3 ms, linear to 0.6 at 4 ms, where a
    # step sets -0.2 (a step at a ramp's end replaces its final value)
    expect = {0.0: 0.1, 0.0015: 0.4, 0.0025: 0.2, 0.003: 0.0, 0.0035: 0.3, 0.004: -0.2,
              0.01: -0.2}
    for t, value in expect.items():
        assert load.at(t) == pytest.approx(value, abs=1e-12), t
    table = table_profile(0.0, ((0.001, 0.2), (0.002, 0.4), (0.003, 0.4), (0.004, 0.0)))
    for t, value in {0.0005: 0.0, 0.001: 0.2, 0.0015: 0.3, 0.0025: 0.4, 0.0035: 0.2,
                     0.005: 0.0}.items():
        assert table.at(t) == pytest.approx(value, abs=1e-12), t
    for bad in ({"ramps": ((0.002, 0.001, 0.0),)},  # end before start
                {"ramps": ((0.001, 0.003, 0.0), (0.002, 0.004, 0.0))},  # overlap
                {"steps": ((0.002, 0.1),), "ramps": ((0.001, 0.003, 0.0),)}):  # step inside
        with pytest.raises(ValueError, match="ramp"):
            LoadProfile(**bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="increase"):
        table_profile(0.0, ((0.002, 0.1), (0.001, 0.2)))


def _run(load: LoadProfile, steps: int, *, freewheel: bool) -> PlantEmulator:
    safety = SafetyParams(safe_state=SafeState.FREEWHEEL) if freewheel else None
    emu = ideal_emulator(motor=MOTOR, load=load, safety=safety)
    emu.start()
    for _ in range(steps):
        emu.step(GateCommand(counter=0, vector=0, enable=not freewheel))
    return emu


@pytest.mark.parametrize("freewheel", [False, True])
def test_the_plant_evaluates_the_profile_exactly(freewheel: bool) -> None:
    load = table_profile(0.05, ((0.0005, 0.2), (0.0015, -0.1), (0.002, 0.3)))
    emu = _run(load, 100, freewheel=freewheel)
    log, samples = emu.log, emu.plant.samples
    for t, value in zip(log.t, log.t_load, strict=True):
        assert value == pytest.approx(load.at(float(t)), abs=1e-15)
    for t, value in zip(samples.t, samples.t_load, strict=True):
        assert value == pytest.approx(load.at(float(t)), abs=1e-15)


def test_a_ramped_load_turns_a_free_rotor_as_the_analytic_solution() -> None:
    # inverter off (freewheel), no current (the back-EMF stays far below u_dc), no friction:
    # J omega' = -T_l(t) with T_l = s t from 0, so omega = -s t^2 / (2 J) and
    # theta = -s t^3 / (6 J); the midpoint load of every sub-step makes omega exact
    slope = 100.0  # N*m/s: 0.25 N*m after 2.5 ms
    end = 0.0025
    load = LoadProfile(ramps=((0.0, end, slope * end),))
    emu = _run(load, 100, freewheel=True)
    samples = emu.plant.samples
    t = np.asarray(samples.t)
    j = MOTOR.j_rotor
    assert np.max(np.abs(np.asarray(samples.i_q))) == 0.0
    assert np.allclose(samples.omega, -slope * t**2 / (2 * j), rtol=1e-12, atol=1e-12)
    # theta: RK4 on omega's quadratic within a 5 µs sub-step (error ~ s h^3 / J per step)
    assert np.allclose(samples.theta, -slope * t**3 / (6 * j), rtol=0.0,
                       atol=100 * slope * 5e-6**3 / j)
    assert math.isclose(float(samples.omega[-1]), -slope * end**2 / (2 * j), rel_tol=1e-12)


@pytest.mark.timeout(300)
def test_scenario_load_ramps_and_tables_drive_the_run(tmp_path) -> None:  # type: ignore[no-untyped-def]
    # [scenario] load_ramps / load_table through the config: the run's true load column is
    # the profile, offline and in a lockstep bench alike (the plant node runs the same
    # kernels), and the ramp loads the drive gradually where a step loads it at once
    from hil.config import BenchConfig
    from hil.report.outputs import trace_arrays
    from hil.runtime.offline import simulate
    from tests.faults.conftest import run_lockstep, short_text

    base = short_text("paper_mpc_position_designed", duration=0.012)
    assert "load_steps = []" in base
    variants = {
        "ramp": "load_steps = []\nload_ramps = [[0.004, 0.008, 0.4]]",
        "table": "load_table = [[0.004, 0.0], [0.006, 0.4], [0.008, 0.1]]",
        "step": "load_steps = [[0.004, 0.4]]",
        "none": "load_steps = []",
    }
    traces = {}
    for name, text in variants.items():
        path = tmp_path / f"{name}.toml"
        path.write_text(base.replace("load_steps = []", text), encoding="utf-8")
        config = BenchConfig.from_toml(path)
        run = simulate(config)
        trace = trace_arrays(config, run.plant, run.firmware)
        for t, value in zip(trace["t"], trace["t_load"], strict=True):
            assert value == pytest.approx(config.scenario.load.at(float(t)), abs=1e-15)
        traces[name] = trace
        if name == "ramp":
            lock = run_lockstep(config)
            assert_columns_equal(lock.trace, trace)
    k = round(0.006 / T_S)
    assert traces["ramp"]["t_load"][k] == pytest.approx(0.2)
    assert traces["table"]["t_load"][k] == pytest.approx(0.4)
    # the short run accelerates at the current limit (i_q ~ 39 A throughout), so the load
    # costs speed by its integral: omega_none - omega = (1/J) int T_l dt, at 6 ms 0.4 * 2 ms
    # for the step and 0.4 * (2 ms)^2 / (2 * 4 ms) for the ramp (10 %: the controller's
    # current differs by ~0.1 A of 39 between the runs)
    j = config.motor.j_rotor
    lost = {name: traces["none"]["omega"][k] - tr["omega"][k] for name, tr in traces.items()}
    assert lost["step"] == pytest.approx(0.4 * 0.002 / j, rel=0.1)
    assert lost["ramp"] == pytest.approx(0.4 * 0.002**2 / (2 * 0.004) / j, rel=0.1)
    # the table: a ramp 0 -> 0.4 N*m over 4-6 ms (the same integral as the ramp's 4-8 ms
    # ramp up to 6 ms, times two: 0.4 * 2 ms / 2)
    assert lost["table"] == pytest.approx(0.4 * 0.002 / 2 / j, rel=0.1)
