"""PlantEmulator: noise stream across refills, actuation delay, logs as read-only snapshots."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sensor_model import Sensors

from firmware_model.signals import GateCommand, PwmCommand
from hil.plant.emulator import NOISE_BLOCK, PlantEmulator
from hil.plant.params import InverterParams, LoadProfile, PmsmParams, SensorParams

MOTOR = PmsmParams(r_s=0.12, l_d=0.33e-3, l_q=0.33e-3, psi_p=0.07 / 7.5, p=5,
                   j_rotor=5.88e-4, b_visc=1e-4)
SENSORS = SensorParams(current_noise_std=0.5)


def _emulator(*, delay: int = 0, pwm: bool = False, seed: int = 4) -> PlantEmulator:
    return PlantEmulator(MOTOR, InverterParams(u_dc=48.0), SENSORS, LoadProfile(),
                         control_period=1e-4 if pwm else 25e-6, pwm=pwm,
                         actuation_delay_steps=delay, rng=np.random.default_rng(seed))


def test_noise_stream_is_the_seeded_block_stream_across_refills() -> None:
    """At rest under the zero vector the codes are pure noise: the same values, in the same
    order, as the Sensors model drawing blocks of NOISE_BLOCK from the same seed."""
    emu = _emulator()
    ref = Sensors(SENSORS, np.random.default_rng(4))
    n = NOISE_BLOCK + 1500  # several refills of the emulator's buffer (2048 steps each)
    got = [emu.start()] + [emu.step(GateCommand(counter=0, vector=0)) for _ in range(n)]
    want = [ref.measure(k, 0.0, 0.0, 0.0) for k in range(n + 1)]
    assert got == want


def test_delay_one_applies_the_previous_command_and_logs_what_acted() -> None:
    emu = _emulator(delay=1)
    emu.start()
    for vector in (4, 6, 2):
        emu.step(GateCommand(counter=0, vector=vector))
    log = emu.log
    assert log.vector.tolist() == [0, 4, 6]  # vector 0 before the first command
    assert log.leg_transitions == 1 + 1  # 000 -> 100 -> 110
    assert all(math.isnan(d) for d in log.duty_a)
    assert emu.steps == 3
    assert log.t.tolist() == pytest.approx([0.0, 25e-6, 50e-6], abs=1e-15)


def test_pwm_rows_carry_the_duties_and_one_period_spans_its_segments() -> None:
    emu = _emulator(pwm=True)
    emu.start()
    emu.step(PwmCommand(counter=0, duty_a_code=4095, duty_b_code=2048, duty_c_code=0))
    log = emu.log
    assert log.vector.tolist() == [-1]
    assert log.duty_a[0] == 1.0
    assert log.duty_c[0] == 0.0
    assert emu.plant.t == pytest.approx(1e-4, abs=1e-15)
    assert log.leg_transitions == 3  # 000 -> 100 -> 110 -> 100 (leg a high all period)
    assert emu.plant.samples.t.size == 21  # every 5 µs over 100 µs, both ends


def test_logs_are_snapshots_and_wrong_commands_are_refused() -> None:
    emu = _emulator()
    with pytest.raises(RuntimeError, match="start"):
        emu.step(GateCommand(counter=0, vector=0))
    emu.start()
    emu.step(GateCommand(counter=0, vector=4))
    first = emu.log
    samples = emu.plant.samples
    with pytest.raises(ValueError, match="read-only"):
        first.i_d[0] = 1.0
    emu.step(GateCommand(counter=0, vector=4))
    assert len(first.t) == 1
    assert len(emu.log.t) == 2
    assert samples.t.size == 6
    with pytest.raises(TypeError, match="GateCommand"):
        emu.step(PwmCommand(counter=0, duty_a_code=0, duty_b_code=0, duty_c_code=0))
    emu.start()  # a new run: the old snapshots are untouched
    assert first.i_d[0] == 0.0
    assert emu.log.t.size == 0
