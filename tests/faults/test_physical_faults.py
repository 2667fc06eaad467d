"""Sensor, power-stage and mechanical faults in lockstep: each one's effect in the true
states (or, for sensors, in what the firmware received and not in the truth), and the
lockstep run equal to its offline twin bit for bit.

Runs are 8 ms of the paper's start (320 MPC steps), the fault from 4 ms on; noise-free
sensors where a measured value is compared with the truth (then the ADC's quantisation,
1/32 A, is the only difference)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from twins import assert_columns_equal

from hil.config import BenchConfig
from hil.faults.report import fault_section
from hil.faults.schedule import parse_cli_fault
from hil.report.outputs import trace_arrays
from hil.runtime.offline import simulate

from .conftest import run_lockstep

T_S = 25e-6
K0 = 160  # 4 ms
LSB = 1.0 / 32.0


def _runs(short_path, fault: str, *, noise: bool = False) -> tuple[dict, dict, BenchConfig]:
    path = short_path(duration=0.008)
    if not noise:
        text = path.read_text(encoding="utf-8")
        text = text.replace("current_noise_std = 0.05", "current_noise_std = 0.0")
        path.write_text(text, encoding="utf-8")
    config = BenchConfig.from_toml(path).with_faults([parse_cli_fault(fault)])
    twin = simulate(config)
    twin_trace = trace_arrays(config, twin.plant, twin.firmware)
    run = run_lockstep(config)
    assert_columns_equal(run.trace, twin_trace)
    section = fault_section(config.faults, twin.link_faults or {}, run_end_s=0.008,
                            physical=twin.physical_faults)
    assert section[0]["injected_at_s"] == pytest.approx(0.004, abs=T_S / 2)
    clean = dataclasses.replace(config, faults=dataclasses.replace(config.faults, entries=()))
    ref = simulate(clean)
    return twin_trace, trace_arrays(clean, ref.plant, ref.firmware), config


@pytest.mark.timeout(300)
def test_current_gain_scales_the_measured_current_not_the_true_one(short_path) -> None:
    tr, ref, _ = _runs(short_path, "current_gain@0.004:phase=a,gain=1.5")
    before, after = slice(0, K0), slice(K0, None)
    assert np.allclose(tr["i_a_meas"][before], tr["i_a"][before], atol=LSB / 2 + 1e-12)
    # after: measured = 1.5 x true, re-quantised (half an LSB of the code, times the gain)
    assert np.allclose(tr["i_a_meas"][after], 1.5 * tr["i_a"][after], atol=1.5 * LSB / 2 + LSB)
    assert np.abs(tr["i_a"][after]).max() > 5.0  # a current worth scaling
    # phase b's sensor is untouched
    assert np.allclose(tr["i_b_meas"], tr["i_b"], atol=LSB / 2 + 1e-12)
    # the true states before the fault are those of the fault-free run
    assert np.array_equal(tr["i_q"][: K0 + 1], ref["i_q"][: K0 + 1])


@pytest.mark.timeout(300)
def test_current_offset_noise_and_stuck(short_path) -> None:
    tr, _, _ = _runs(short_path, "current_offset@0.004:phase=b,offset=2.0")
    assert np.allclose(tr["i_b_meas"][K0:] - tr["i_b"][K0:], 2.0, atol=LSB / 2 + 1e-12)
    tr, _, _ = _runs(short_path, "current_stuck@0.004:phase=a")
    assert np.all(tr["i_a_meas"][K0:] == tr["i_a_meas"][K0])
    assert np.ptp(tr["i_a"][K0:]) > 1.0  # while the true current moves
    tr, _, _ = _runs(short_path, "current_noise@0.004:phase=a,std=1.0")
    err = tr["i_a_meas"][K0:] - tr["i_a"][K0:]
    # 160 samples of N(0, 1 A) (+ quantisation): the sample std within 25 % of 1 A
    assert 0.75 < float(np.std(err)) < 1.25


@pytest.mark.timeout(300)
def test_encoder_glitch_freeze_and_noise(short_path) -> None:
    counts = 65536
    tr, _, _ = _runs(short_path, "encoder_glitch@0.004:counts=500")
    true = np.floor(tr["theta"] / (2 * np.pi) * counts).astype(np.int64) % counts
    assert np.all((tr["encoder"][:K0] - true[:K0]) % counts == 0)
    assert np.all((tr["encoder"][K0:] - true[K0:]) % counts == 500)
    tr, _, _ = _runs(short_path, "encoder_freeze@0.004")
    assert np.all(tr["encoder"][K0:] == tr["encoder"][K0])
    assert tr["theta"][-1] - tr["theta"][K0] > 0.05  # the rotor turns on
    tr, _, _ = _runs(short_path, "encoder_noise@0.004:std_counts=20")
    true = np.floor(tr["theta"] / (2 * np.pi) * counts).astype(np.int64) % counts
    err = ((tr["encoder"][K0:] - true[K0:] + counts // 2) % counts) - counts // 2
    assert 15 < float(np.std(err)) < 25


@pytest.mark.timeout(300)
def test_open_phase_keeps_that_current_exactly_zero(short_path) -> None:
    tr, _, _ = _runs(short_path, "open_phase@0.004:phase=a")
    assert np.abs(tr["i_a"][K0 - 5: K0]).max() > 1.0  # phase a was carrying current
    assert np.all(tr["i_a"][K0 + 1:] == 0.0)  # exactly zero from the first period on
    # the other two are the series circuit: i_b = -i_c
    assert np.allclose(tr["i_b"][K0 + 1:], -tr["i_c"][K0 + 1:], atol=1e-9)
    assert np.abs(tr["i_b"][K0 + 1:]).max() > 1.0


@pytest.mark.timeout(300)
def test_gate_stuck_high_forces_the_leg(short_path) -> None:
    tr, ref, _ = _runs(short_path, "gate_stuck@0.004:phase=a,state=high")
    # the leg is forced on: the currents leave the fault-free run's
    assert not np.allclose(tr["i_a"][K0 + 1:], ref["i_a"][K0 + 1:], atol=0.5)


@pytest.mark.timeout(300)
def test_dc_link_sag_lowers_the_applied_voltage(short_path) -> None:
    tr, ref, _ = _runs(short_path, "dc_link_sag@0.004:u_dc=24")
    assert np.all(tr["u_dc"][:K0] == 48.0)
    assert np.all(tr["u_dc"][K0 + 1:] == 24.0)
    # half the voltage: the same vectors drive the current up more slowly
    assert not np.array_equal(tr["i_q"][K0 + 1:], ref["i_q"][K0 + 1:])


@pytest.mark.timeout(300)
def test_load_impulse_adds_torque_over_its_window(short_path) -> None:
    tr, ref, _ = _runs(short_path, "load_impulse@0.004+0.002:torque=0.5")
    inside = slice(K0, K0 + 80)
    assert np.allclose(tr["t_load"][inside] - ref["t_load"][inside], 0.5)
    assert np.allclose(tr["t_load"][K0 + 81:], ref["t_load"][K0 + 81:])
    assert np.allclose(tr["t_load"][:K0], ref["t_load"][:K0])


@pytest.mark.timeout(300)
def test_dc_link_sag_lowers_the_supply_behind_the_dc_link_model(short_path) -> None:
    # with [dc_link] the sag acts on the supply: the 4 mF link (0.05 ohm, tau = 0.2 ms)
    # follows it through its RC dynamics instead of stepping
    path = short_path(duration=0.008, keys={"dc_link": {
        "capacitance": "4.0e-3", "r_source": "0.05", "rectifier": "false"}})
    config = BenchConfig.from_toml(path).with_faults(
        [parse_cli_fault("dc_link_sag@0.004:u_dc=24")])
    twin = simulate(config)
    tr = trace_arrays(config, twin.plant, twin.firmware)
    run = run_lockstep(config)
    assert_columns_equal(run.trace, tr)
    u = tr["u_dc"]
    clean = dataclasses.replace(config, faults=dataclasses.replace(config.faults, entries=()))
    clean_run = simulate(clean)
    ref = trace_arrays(clean, clean_run.plant, clean_run.firmware)
    # the link as without the sag up to the fault (sagging by r_source times the current)
    assert np.array_equal(u[: K0 + 1], ref["u_dc"][: K0 + 1])
    assert 40.0 < u[K0 + 1] < 48.0  # one period (tau / 8) into the RC: not a step
    # after 10 tau the link sits at the sagged supply, less r_source times the drawn current
    i_peak = np.max(np.abs([tr["i_a"], tr["i_b"], tr["i_c"]]))
    late = u[K0 + 80:]
    assert np.all(np.abs(late - 24.0) <= 0.05 * i_peak + 0.5)
