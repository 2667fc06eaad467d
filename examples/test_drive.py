"""A user's test suite for a servo drive, written with the bench's pytest plugin.

The same file runs unchanged in every mode; the bench config picks the drive (controller,
motor) and the scenario file the working cycle::

    pytest examples/ --hil-mode offline                   # the offline twin, no bus
    pytest examples/ --hil-mode lockstep --junitxml=r.xml  # plant + firmware on a bus
    pytest examples/ --hil-mode lockstep --hil-interface socketcan --hil-channel vcan0
    pytest examples/ --hil-mode realtime --hil-artifacts runs/examples

Each test's runs (metrics.json, trace.npz, drive.json, run.png, the bus recording) land
under its artefacts folder, linked from the JUnit XML.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from hil.testing import HilBench

DRIVE = "../bench_configs/paper_mpc_realtime.toml"  # full FCS-MPC, designed weights, actuation
# delay 1 (each vector acts one period after its measurement, as a real drive): every mode
COUNT = 9.587e-5  # rad, one encoder count (2*pi / 65536)


def test_position_move_settles_in_its_window(hil_bench: HilBench) -> None:
    run = hil_bench.run(DRIVE, scenario="scenarios/short_move.toml")
    # the reference reaches 0.5 rad at 27.8 ms; the rotor within ~10 counts 3 ms later
    run.settles_within("theta", target=0.5, tol=1e-3, after=0.0278, within=0.003)
    # following error during the move: the i_max = 40 A limit and the reversal of the
    # acceleration at the triangle's peak cost ~2 mrad
    run.stays_within("position_error", tol=3e-3)
    run.overshoot_below("theta", target=0.5, limit=1e-3, start=0.02)


def test_load_step_recovery(hil_bench: HilBench) -> None:
    run = hil_bench.run(DRIVE, scenario="scenarios/load_step.toml")
    # 0.4 N*m at 5 ms pushes the held rotor back by ~2.4 mrad (the loop's stiffness),
    # the EKF's load estimate then feeds it forward: back within 5 counts in 15 ms
    run.stays_within("position_error", tol=3e-3)
    run.settles_within("position_error", target=0.0, tol=5 * COUNT, after=0.005, within=0.015)


def test_disable_stops_driving_and_re_enable_holds(hil_bench: HilBench) -> None:
    run = hil_bench.run(DRIVE, scenario="scenarios/enable_disable.toml")
    # disable at 24 ms: the drive stops driving the inverter at that very control step
    run.reaches_safe_state_within(25e-6, after=0.024)
    assert run.state_at(0.027) == "SWITCH_ON_DISABLED"
    # unloaded and at standstill, the rotor stays put while disabled
    run.stays_within("theta", lo=0.29, hi=0.31, start=0.024, end=0.030)
    # re-enabled at 30 ms it holds where it is (no jump), then moves back to 0
    run.stays_within("position_error", tol=1e-3, start=0.030, end=0.032)
    run.settles_within("theta", target=0.0, tol=1e-3, after=0.052, within=0.002)


@pytest.mark.hil_modes("realtime")
def test_real_time_move_meets_its_deadlines(hil_bench: HilBench) -> None:
    # real time only: the plant ticks every T_s * time_scale on the wall clock
    run = hil_bench.run(DRIVE, scenario="scenarios/short_move.toml")
    run.no_deadline_misses()
    run.settles_within("theta", target=0.5, tol=2e-3, after=0.0278, within=0.005)
