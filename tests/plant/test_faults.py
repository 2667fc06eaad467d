"""Physical faults (hil.plant.faults): each kind's effect on the TRUE states and on what the
sensors report, and the schedule applied identically step by step and in the offline loop."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest
from rig import MOTOR, T_S, ideal_emulator

from firmware_model.firmware import build_firmware
from firmware_model.signals import GateCommand
from hil.config import BenchConfig
from hil.plant.faults import (
    CurrentGain,
    CurrentNoise,
    CurrentOffset,
    CurrentStuck,
    DcLinkSag,
    EncoderFreeze,
    EncoderGlitch,
    EncoderNoise,
    FaultWindow,
    GateStuck,
    LoadImpulse,
    OpenPhase,
    PlantFaultSchedule,
    Stall,
    fault_from_params,
)
from hil.report.outputs import trace_arrays
from hil.runtime.offline import simulate
from tests.shipped import short_cycle_doc

if TYPE_CHECKING:
    from hil.plant.emulator import PlantEmulator
    from hil.plant.params import LoadProfile

ROOT = Path(__file__).resolve().parents[2]
LSB = 1.0 / 32.0
TAU = MOTOR.l_d / MOTOR.r_s
ATOL = 1e-9  # A, RK4 at 5 µs against the analytic RL solution (see test_safe_state.py)
SQRT3 = math.sqrt(3.0)


def _open_loop(faults: tuple[FaultWindow, ...], vectors: list[int], *, omega0: float = 0.0,
               u_dc: float = 48.0, noise: float = 0.0,
               load: LoadProfile | None = None) -> PlantEmulator:
    emu = ideal_emulator(u_dc=u_dc, load=load, noise=noise, seed=3, faults=faults)
    emu.start()
    if omega0:
        emu.plant.f[12] = omega0  # layout.OMEGA: a spinning start for the encoder tests
    for v in vectors:
        emu.step(GateCommand(counter=0, vector=v))
    return emu


def _vectors(n: int = 400) -> list[int]:
    rng = np.random.default_rng(5)
    return [int(v) for v in rng.integers(0, 8, size=n)]


def _true_phase(log: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (np.asarray(log.i_a), np.asarray(log.i_b), np.asarray(log.i_c))  # type: ignore[attr-defined]


def _meas(emu: PlantEmulator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    log = emu.log
    return np.asarray(log.i_a_meas), np.asarray(log.i_b_meas), np.asarray(log.encoder)


START = 100 * T_S  # faults from step 100 ...
STOP = 300 * T_S   # ... to step 300


def _window(fault: object, *, to_end: bool = False) -> tuple[FaultWindow, ...]:
    return (FaultWindow(fault=fault, start_s=START,
                        duration_s=None if to_end else STOP - START),)


# ---------------------------------------------------------------------- sensors
@pytest.mark.parametrize(("fault", "expect"), [
    (CurrentGain(phase="a", gain=1.5), lambda i: 1.5 * i),  # type: ignore[arg-type]
    (CurrentOffset(phase="a", offset=2.0), lambda i: i + 2.0),  # type: ignore[arg-type]
])
def test_current_gain_and_offset_change_the_reading_not_the_current(fault, expect) -> None:  # type: ignore[no-untyped-def]
    vectors = _vectors()
    clean = _open_loop((), vectors)
    faulty = _open_loop(_window(fault), vectors)
    # the true states are the same bits
    for name in ("i_d", "i_q", "omega", "theta", "i_a", "i_b"):
        assert np.array_equal(getattr(clean.log, name), getattr(faulty.log, name)), name
    i_a = _true_phase(faulty.log)[0]
    meas_a, meas_b, _ = _meas(faulty)
    on = np.zeros(len(i_a), dtype=bool)
    on[100:300] = True
    # rows hold measurement k (sampled at t_k) and the true state at t_k; no noise: LSB/2
    np.testing.assert_allclose(meas_a[on], expect(i_a[on]), rtol=0, atol=LSB / 2 + 1e-12)
    np.testing.assert_allclose(meas_a[~on], i_a[~on], rtol=0, atol=LSB / 2 + 1e-12)
    assert np.array_equal(meas_b, _meas(clean)[1])
    assert np.max(np.abs(meas_a[on] - i_a[on])) > 4 * LSB  # the fault is visible


def test_current_noise_adds_seeded_noise_of_its_std() -> None:
    vectors = _vectors(2400)
    fault = CurrentNoise(phase="b", std=0.8, seed=7)
    faulty = _open_loop((FaultWindow(fault=fault, start_s=START, duration_s=2000 * T_S),),
                        vectors)
    again = _open_loop((FaultWindow(fault=fault, start_s=START, duration_s=2000 * T_S),),
                       vectors)
    assert np.array_equal(faulty.log.i_b_meas, again.log.i_b_meas)  # deterministic
    err = np.asarray(faulty.log.i_b_meas) - _true_phase(faulty.log)[1]
    on = err[100:2100]
    # 2000 samples: the sample std is within 5 % of 0.8 A (3.5 sigma of its spread is
    # 0.8 * 3.5 / sqrt(2 * 2000) = 4.4 %); the LSB quantisation adds 1/32/sqrt(12) A
    assert np.std(on) == pytest.approx(math.hypot(0.8, LSB / math.sqrt(12)), rel=0.05)
    assert np.max(np.abs(err[:100])) <= LSB / 2 + 1e-12
    assert np.max(np.abs(err[2100:])) <= LSB / 2 + 1e-12


def test_current_stuck_holds_the_last_reading() -> None:
    vectors = _vectors()
    emu = _open_loop(_window(CurrentStuck(phase="a")), vectors)
    meas_a = np.asarray(emu.log.i_a_meas)
    i_a = _true_phase(emu.log)[0]
    assert np.all(meas_a[100:300] == meas_a[99])  # stuck at the reading before
    assert np.ptp(i_a[100:300]) > 10 * LSB  # while the true current moves
    np.testing.assert_allclose(meas_a[300:], i_a[300:], rtol=0, atol=LSB / 2 + 1e-12)
    fixed = _open_loop(_window(CurrentStuck(phase="b", value=-3.0)), vectors)
    assert np.all(np.asarray(fixed.log.i_b_meas)[100:300] == -3.0)


def _clean_count(theta: np.ndarray) -> np.ndarray:
    return np.floor((theta % (2 * np.pi)) / (2 * np.pi) * 65536).astype(np.int64) % 65536


def test_encoder_glitch_freeze_and_noise() -> None:
    vectors = [0] * 400  # coasting at 100 rad/s: the count advances ~26 per step
    glitch = _open_loop(_window(EncoderGlitch(counts=-500)), vectors, omega0=100.0)
    enc, theta = np.asarray(glitch.log.encoder), np.asarray(glitch.log.theta)
    clean = _clean_count(theta)
    assert np.array_equal(enc[100:300], (clean[100:300] - 500) % 65536)
    assert np.array_equal(enc[:100], clean[:100])
    assert np.array_equal(enc[300:], clean[300:])

    frozen = _open_loop(_window(EncoderFreeze()), vectors, omega0=100.0)
    enc = np.asarray(frozen.log.encoder)
    assert np.all(enc[100:300] == enc[99])
    assert np.ptp(np.asarray(frozen.log.theta)[100:300]) > 0.05  # the rotor moved on
    assert np.array_equal(enc[300:], _clean_count(np.asarray(frozen.log.theta))[300:])

    noisy = _open_loop(_window(EncoderNoise(std_counts=20.0, seed=2)), vectors, omega0=100.0)
    diff = (np.asarray(noisy.log.encoder) - _clean_count(np.asarray(noisy.log.theta)) + 32768) \
        % 65536 - 32768
    assert np.all(diff[:100] == 0)
    assert np.all(diff[300:] == 0)
    # 200 samples: std within 20 % of 20 counts (3 sigma of the sample std: 15 %)
    assert np.std(diff[100:300]) == pytest.approx(20.0, rel=0.2)


# ----------------------------------------------------------------- power stage
def _short_config(**safety: object) -> BenchConfig:
    path = ROOT / "bench_configs" / "paper_mpc_position_designed.toml"
    data = short_cycle_doc(path, duration=0.02, load_at=0.012, start=0.001, stop=1.0)
    if safety:
        data["safety"] = safety
    return BenchConfig.from_dict(data, source="short", path=path)


def test_open_phase_keeps_that_current_exactly_zero_in_closed_loop() -> None:
    config = _short_config()
    onset = 0.006
    schedule = PlantFaultSchedule((FaultWindow(fault=OpenPhase(phase="c"), start_s=onset,
                                               duration_s=0.008),))
    result = simulate(config, faults=schedule)
    log = result.plant
    t = np.asarray(log.t)
    i_a, i_b, i_c = _true_phase(log)
    on = (t >= onset - 1e-12) & (t < onset + 0.008 - 1e-12)
    on[np.argmax(on)] = False  # row k0 is the state at the onset instant, before it acted
    assert np.max(np.abs(i_c[t < onset - T_S])) > 1.0  # it carried current before
    assert np.all(i_c[on] == 0.0)  # exactly zero while open
    assert np.all(i_a[on] == -i_b[on])  # the other two in series
    assert np.max(np.abs(i_a[on])) > 1.0
    # consistent with the dq state: the phase currents of (i_d, i_q) at p*theta
    th = MOTOR.p * np.asarray(log.theta)
    i_alpha = np.asarray(log.i_d) * np.cos(th) - np.asarray(log.i_q) * np.sin(th)
    i_beta = np.asarray(log.i_d) * np.sin(th) + np.asarray(log.i_q) * np.cos(th)
    np.testing.assert_allclose(i_alpha[on], i_a[on], rtol=0, atol=1e-12)
    np.testing.assert_allclose((-0.5 * i_alpha + 0.5 * SQRT3 * i_beta)[on], i_b[on], rtol=0,
                               atol=1e-12)
    # afterwards the third phase conducts again
    assert np.max(np.abs(i_c[t > onset + 0.009])) > 0.5


def test_gate_stuck_high_applies_its_leg_whatever_the_command() -> None:
    """Leg a stuck high, command 000: the stage applies 100, at standstill theta = 0 an RL
    rise along d, i_d = 2 u_dc / (3 R) (1 - exp(-t / tau)) from the onset."""
    emu = _open_loop(_window(GateStuck(phase="a", state="high"), to_end=True), [0] * 200)
    t = np.asarray(emu.log.t)
    i_d = np.asarray(emu.log.i_d)
    assert np.all(i_d[:101] == 0.0)
    i_inf = 2 * 48.0 / (3 * MOTOR.r_s)
    np.testing.assert_allclose(i_d[101:], i_inf * (1 - np.exp(-(t[101:] - START) / TAU)),
                               rtol=0, atol=ATOL)
    # leg a stuck off under command 100: its positive current free-wheels through the lower
    # diode, so all three terminals sit at 0 V: the RL decay of a short circuit
    off = _open_loop(_window(GateStuck(phase="a", state="off"), to_end=True), [4] * 200)
    i_d = np.asarray(off.log.i_d)
    i0 = i_d[100]
    np.testing.assert_allclose(i_d[101:], i0 * np.exp(-(t[101:] - START) / TAU), rtol=0,
                               atol=ATOL)
    assert np.all(np.asarray(off.log.i_a)[101:] > 0.0)


def test_dc_link_sag_lowers_the_applied_voltage() -> None:
    """Vector 100 at standstill: i_d = 2 u / (3 R) (1 - exp(-t/tau)); at 24 V half of 48 V."""
    sag = _window(DcLinkSag(u_dc=24.0), to_end=True)
    emu = _open_loop((FaultWindow(fault=DcLinkSag(u_dc=24.0), start_s=0.0),), [4] * 200)
    t = np.asarray(emu.log.t)
    np.testing.assert_allclose(emu.log.i_d, 2 * 24.0 / (3 * MOTOR.r_s) * (1 - np.exp(-t / TAU)),
                               rtol=0, atol=ATOL)
    assert np.all(np.asarray(emu.log.u_dc) == 24.0)
    ramp = _open_loop((FaultWindow(fault=DcLinkSag(u_dc=24.0, ramp_s=100 * T_S),
                                   start_s=START),), [4] * 300)
    u = np.asarray(ramp.log.u_dc)
    assert np.all(u[:101] == 48.0)
    assert u[150] == pytest.approx(36.0, abs=0.25)  # halfway down the ramp
    assert np.all(u[201:] == 24.0)
    assert np.all(np.diff(u) <= 0.0)
    del sag


# ------------------------------------------------------------------- mechanics
def test_stall_holds_omega_at_zero_and_load_impulse_adds_torque() -> None:
    config = _short_config()
    schedule = PlantFaultSchedule((
        FaultWindow(fault=Stall(), start_s=0.004, duration_s=0.004),
        FaultWindow(fault=LoadImpulse(torque=0.3), start_s=0.014, duration_s=0.002),
    ))
    result = simulate(config, faults=schedule)
    log = result.plant
    t = np.asarray(log.t)
    w = np.asarray(log.omega)
    stalled = (t > 0.004 + 1e-9) & (t < 0.008 - 1e-9)
    assert np.max(np.abs(w[t < 0.004 - T_S])) > 5.0  # it was turning
    assert np.all(w[stalled] == 0.0)
    assert np.ptp(np.asarray(log.theta)[stalled]) == 0.0
    assert np.max(np.hypot(log.i_d, log.i_q)[stalled]) > 5.0  # the controller still pushes
    assert np.max(np.abs(w[t > 0.009])) > 5.0  # released, it turns again
    t_load = np.asarray(log.t_load)
    base = np.where(t >= 0.012 - 1e-12, 0.4, 0.0)
    impulse = (t >= 0.014 - 1e-12) & (t < 0.016 - 1e-12)
    np.testing.assert_array_equal(t_load[impulse], base[impulse] + 0.3)
    np.testing.assert_array_equal(t_load[~impulse], base[~impulse])


# ------------------------------------------------------------------- schedule
def test_offline_chunks_and_per_step_application_are_bit_identical() -> None:
    """The offline loop writes the faults between compiled chunks, the plant node before
    every step: the same buffers at the same steps, so a lockstep fault run equals its
    offline twin. Checked by stepping the emulator and the firmware by hand."""
    config = _short_config()
    schedule = PlantFaultSchedule((
        FaultWindow(fault=CurrentNoise(phase="a", std=0.3, seed=4), start_s=0.002,
                    duration_s=0.003),
        FaultWindow(fault=OpenPhase(phase="b"), start_s=0.0061, duration_s=0.002),
        FaultWindow(fault=EncoderGlitch(counts=30), start_s=0.009, duration_s=T_S),
        FaultWindow(fault=DcLinkSag(u_dc=40.0, ramp_s=0.002), start_s=0.01),
    ))
    offline = simulate(config, faults=schedule)
    from hil.runtime.offline import build_plant

    plant = build_plant(config, schedule)
    firmware = build_firmware(config.firmware)
    meas = plant.start()
    for _ in range(config.steps):
        meas = plant.step(firmware.step(meas))
    twin = plant.log
    for name in ("t", "theta", "omega", "i_d", "i_q", "i_a_meas", "i_b_meas", "encoder",
                 "vector", "i_a", "i_b", "i_c", "u_dc"):
        assert np.array_equal(getattr(offline.plant, name), getattr(twin, name)), name
    arrays = trace_arrays(config, offline.plant, offline.firmware)
    assert arrays["u_dc"][-1] == 40.0


def test_fault_from_params_builds_and_refuses() -> None:
    assert fault_from_params("open_phase", {"phase": "B"}) == OpenPhase(phase="b")  # type: ignore[arg-type]
    assert fault_from_params("encoder_glitch", {"counts": 12.0}) == EncoderGlitch(counts=12)
    assert fault_from_params("gate_stuck", {"phase": "c", "state": "off"}).state.value == "off"
    with pytest.raises(ValueError, match="unknown plant fault kind"):
        fault_from_params("melt", {})
    with pytest.raises(ValueError, match="unknown parameter 'gian'"):
        fault_from_params("current_gain", {"gian": 2.0})
    with pytest.raises(ValueError, match="phase must be one of a, b"):
        fault_from_params("current_offset", {"phase": "c"})
    with pytest.raises(ValueError, match="u_dc"):
        fault_from_params("dc_link_sag", {"u_dc": -5.0})
    with pytest.raises(ValueError, match="duration_s"):
        FaultWindow(fault=Stall(), start_s=0.0, duration_s=0.0)
