"""Latches with a stated bound besides the watchdog's (``hil.faults.latch``):

* the firmware's safe-state request: ``[link] max_invalid_measurements`` invalid
  measurement frames in a row (here corrupt CRCs on every measurement) make the firmware
  send ``enable = 0`` and stop commanding; the lockstep run equals its offline twin bit for
  bit (the twin and the plant's shadow mirror the request), the plant latches on it, and
  the faults section reports detection, reaction and time to safe state against
  ``max_invalid_measurements + 1`` periods;
* a protection trip caused by a physical fault (a stuck current sensor: the controller
  drives the true current past ``i_trip``): latched within one control period of the true
  current crossing the trip level, found in the true-state samples.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from typing import TYPE_CHECKING

import numpy as np
import pytest
from twins import assert_columns_equal

from hil.config import BenchConfig
from hil.faults.latch import run_latch
from hil.faults.report import Latch, fault_section, latch_met_bounds
from hil.faults.schedule import parse_cli_fault
from hil.plant.params import LatchCause
from hil.report.outputs import trace_arrays
from hil.runtime.offline import simulate

from .conftest import run_lockstep

if TYPE_CHECKING:
    from pathlib import Path

HIL = [sys.executable, "-m", "hil.cli.main"]
T_S = 25e-6
K0 = 160  # the faults start at 4 ms


def _twin_and_lockstep(config: BenchConfig) -> tuple[dict, object, object]:
    twin = simulate(config)
    trace = trace_arrays(config, twin.plant, twin.firmware)
    run = run_lockstep(config)
    assert sorted(run.trace) == sorted(trace)
    assert_columns_equal(run.trace, trace)
    return trace, twin, run


@pytest.mark.timeout(300)
@pytest.mark.parametrize("limit", [10, 4])
def test_invalid_measurements_request_the_safe_state_in_lockstep_as_offline(
        short_path, limit: int) -> None:
    path = short_path(keys={"link": {"max_invalid_measurements": str(limit)}})
    config = BenchConfig.from_toml(path).with_faults(
        [parse_cli_fault("corrupt_crc@0.004+0.002:every=1,target=measurement")])
    trace, twin, run = _twin_and_lockstep(config)
    assert run.firmware.counters.safe_state_requests == 1
    # the request answers the limit-th invalid measurement (k0 + limit - 1) and is applied
    # in that step: the latch shows from there, the DISABLE bit first
    latch = trace["latch"]
    first = int(np.flatnonzero(latch)[0])
    assert first == K0 + limit - 1
    assert latch[first] == int(LatchCause.DISABLE)
    # no command after it: the plant's watchdog follows watchdog_ticks (50) periods after
    # the last command (answering k0 - 1 ... the request echoes k0), then safe_hold_s
    assert twin.watchdog_step == K0 + config.timing.watchdog_ticks
    assert len(latch) == twin.watchdog_step + round(config.safety.safe_hold_s / T_S)
    assert latch[twin.watchdog_step] == int(LatchCause.DISABLE | LatchCause.WATCHDOG)
    # the firmware stepped on nothing after the request: its record holds the last row
    assert np.all(np.diff(trace["theta_ref"][first:]) == 0.0)

    found = run_latch(config, twin.plant, twin.watchdog_step, twin.samples)
    assert found is not None
    section = fault_section(config.faults, twin.link_faults or {},
                            run_end_s=len(latch) * T_S, latch=found, period_s=T_S)
    nodes = {"plant": run.plant.faults_json(), "firmware": run.firmware.faults_json()}
    assert fault_section(config.faults, nodes, run_end_s=len(latch) * T_S, latch=found,
                         period_s=T_S) == section
    item = section[0]
    assert item["injected_at_s"] == pytest.approx(K0 * T_S)
    assert item["detected_at_s"] == pytest.approx(K0 * T_S)
    assert item["detected_by"] == "firmware E2E receiver: Measurement rejected"
    assert "firmware safe-state request" in item["reaction"]
    assert item["time_to_safe_state_s"] == pytest.approx((limit - 1) * T_S)
    assert item["bound_s"] == pytest.approx((limit + 1) * T_S)
    assert item["met_bound"] is True


@pytest.mark.timeout(600)
def test_safe_state_request_ends_simulate_and_bench_as_a_fault_latch(
        short_path, tmp_path: Path) -> None:
    config = short_path()
    fault = "corrupt_crc@0.004+0.002:every=1,target=measurement"
    runs = {}
    for sub in ("simulate", "bench"):
        out = tmp_path / sub
        proc = subprocess.run([*HIL, sub, str(config), "--out", str(out), "--no-progress",
                               "--fault", fault, *(["--no-plots"] if sub == "bench" else [])],
                              capture_output=True, text=True, timeout=500, check=False)
        assert proc.returncode == 0, proc.stderr  # the reaction met its bound
        assert "fault latch at step 169" in proc.stderr
        runs[sub] = out
    metrics = json.loads((runs["simulate"] / "metrics.json").read_text())
    timing = json.loads((runs["bench"] / "timing.json").read_text())
    assert metrics["ended_by"] == timing["ended_by"] == "fault_latch"
    assert timing["faults"] == metrics["faults"]
    item = metrics["faults"][0]
    assert item["safe_state_at_s"] == pytest.approx((K0 + 9) * T_S)
    assert item["met_bound"] is True
    with np.load(runs["simulate"] / "trace.npz") as a, np.load(runs["bench"] / "trace.npz") as b:
        assert_columns_equal(b, a)


@pytest.mark.timeout(300)
def test_a_stuck_current_sensor_trips_over_current_within_its_bound(short_path) -> None:
    # the sensor of phase a freezes at 4 ms: the controller no longer sees that current and
    # drives the true current past i_trip (57.6 A); the plant's trip latches the safe state
    config = BenchConfig.from_toml(short_path()).with_faults(
        [parse_cli_fault("current_stuck@0.004:phase=a")])
    trace, twin, _ = _twin_and_lockstep(config)
    latch = trace["latch"]
    first = int(np.flatnonzero(latch)[0])
    assert latch[first] == int(LatchCause.OVER_CURRENT)
    assert first > K0
    # the true crossing, from the samples (every 5 µs), independent of the plant's check
    s = twin.samples
    th = config.motor.p * np.asarray(s.theta)
    i_a = np.asarray(s.i_d) * np.cos(th) - np.asarray(s.i_q) * np.sin(th)
    i_b = (np.asarray(s.i_d) * np.cos(th - 2 * math.pi / 3)
           - np.asarray(s.i_q) * np.sin(th - 2 * math.pi / 3))
    peak = np.max(np.abs([i_a, i_b, i_a + i_b]), axis=0)
    cross = float(np.asarray(s.t)[np.flatnonzero(peak > config.safety.i_trip)[0]])
    assert (first - 1) * T_S < cross <= first * T_S + 1e-12  # latched in the crossing's period
    found = run_latch(config, twin.plant, twin.watchdog_step, twin.samples)
    assert found is not None
    assert found.cause == "plant over-current trip"
    assert found.deadline_s == pytest.approx(cross + T_S)
    item = fault_section(config.faults, {}, run_end_s=len(latch) * T_S, latch=found,
                         period_s=T_S, physical=twin.physical_faults)[0]
    assert item["detected_by"] == "plant over-current trip"
    assert item["time_to_safe_state_s"] == pytest.approx(first * T_S - 0.004)
    assert item["bound_s"] == pytest.approx(cross + T_S - 0.004)
    assert item["met_bound"] is True
    # the safe state (active short circuit) holds: no vector reaches the legs after it
    assert np.all(latch[first:] != 0)


@pytest.mark.timeout(300)
def test_trip_exit_codes_follow_the_bound(short_path, tmp_path: Path) -> None:
    config = short_path()
    proc = subprocess.run([*HIL, "simulate", str(config), "--out", str(tmp_path / "s"),
                           "--no-progress", "--fault", "current_gain@0.004:phase=a,gain=0.3"],
                          capture_output=True, text=True, timeout=200, check=False)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((tmp_path / "s" / "metrics.json").read_text())
    assert metrics["ended_by"] == "fault_latch"
    item = metrics["faults"][0]
    assert item["bound_s"] is not None
    assert item["met_bound"] is True
    assert item["time_to_safe_state_s"] <= item["bound_s"]
    # the same report judged against a trip that came later than its deadline, or with no
    # true crossing at all: the bound is missed (exit 1 in the CLI)
    schedule = BenchConfig.from_toml(config).with_faults(
        [parse_cli_fault("current_gain@0.004:phase=a,gain=0.3")]).faults
    late = Latch(t_s=0.006, cause="plant over-current trip", bound_s=math.inf,
                 deadline_s=0.005)
    never = Latch(t_s=0.006, cause="plant over-current trip", bound_s=math.inf,
                  deadline_s=-math.inf)
    for latch, bound in ((late, 0.001), (never, None)):
        item = fault_section(schedule, {}, run_end_s=0.012, latch=latch, period_s=T_S)[0]
        assert item["bound_s"] == (pytest.approx(bound) if bound is not None else None)
        assert item["met_bound"] is False
        assert not latch_met_bounds([item])


DC_LINK = {"capacitance": "4.0e-4", "r_source": "0.05", "u_trip": "52.0"}


@pytest.mark.timeout(300)
def test_regeneration_into_the_dc_link_trips_over_voltage_within_its_bound(
        short_path, tmp_path: Path) -> None:
    # from 6 ms an overhauling load (-1 N*m at ~60 rad/s: ~60 W fed back) charges the
    # 0.4 mF link (a diode front end) past its 52 V trip: the safe state latches at the end
    # of the period in which the link crossed it
    path = short_path(keys={"dc_link": DC_LINK})
    fault = "load_impulse@0.006:torque=-1.0"
    config = BenchConfig.from_toml(path).with_faults([parse_cli_fault(fault)])
    trace, _, _ = _twin_and_lockstep(config)
    latch, u_dc = trace["latch"], trace["u_dc"]
    first = int(np.flatnonzero(latch)[0])
    assert latch[first] == int(LatchCause.OVER_VOLTAGE)
    assert u_dc[first] >= 52.0 > u_dc[first - 1]
    assert np.all(u_dc[: round(0.006 / T_S)] < 52.0)
    proc = subprocess.run([*HIL, "simulate", str(path), "--out", str(tmp_path / "s"),
                           "--no-progress", "--fault", fault],
                          capture_output=True, text=True, timeout=200, check=False)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((tmp_path / "s" / "metrics.json").read_text())
    assert metrics["ended_by"] == "fault_latch"
    item = metrics["faults"][0]
    assert item["detected_by"] == "plant over-voltage trip"
    assert item["safe_state_at_s"] == pytest.approx(first * T_S)
    # the link's state is known per period: the crossing lies in step first - 1, the trip
    # latches at its end; bound = that step + one period from the injection
    assert item["bound_s"] == pytest.approx(first * T_S - 0.006)
    assert item["time_to_safe_state_s"] <= item["bound_s"] + 1e-12
    assert item["met_bound"] is True
