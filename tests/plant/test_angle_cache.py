"""The angle cache (hil.plant.pmsm.angle_cos_sin): one cos/sin pair per state, the same
IEEE values as computing it each time."""

from __future__ import annotations

import math

from hil.plant import layout as lay
from hil.plant.motor import PmsmPlant
from hil.plant.params import LoadProfile
from hil.plant.pmsm import angle_cos_sin, phase_currents_cs, phase_currents_dq
from tests.plant.rig import MOTOR


def _plant() -> PmsmPlant:
    return PmsmPlant(MOTOR, LoadProfile())


def test_cached_pair_equals_a_fresh_one_bit_for_bit() -> None:
    f = _plant().f
    p = f[lay.POLES]
    for th in (0.3, 0.3, -1.25, 1e-300, 12.5, 12.5, 0.3):  # repeats hit the cache
        c, s = angle_cos_sin(f, th)
        assert (c, s) == (math.cos(p * th), math.sin(p * th))
        assert f[lay.ANGLE] == th


def test_zero_angle_keeps_the_sign_of_its_argument() -> None:
    f = _plant().f
    p = f[lay.POLES]
    for th in (0.0, -0.0, 0.0):  # 0 == -0: not cached, the sine's zero has its sign
        _, s = angle_cos_sin(f, th)
        assert math.copysign(1.0, s) == math.copysign(1.0, math.sin(p * th))


def test_phase_currents_from_the_pair_equal_those_from_the_angle() -> None:
    f = _plant().f
    th = 0.7
    c, s = angle_cos_sin(f, th)
    assert phase_currents_cs(3.0, -7.5, c, s) == phase_currents_dq(3.0, -7.5, f[lay.POLES] * th)


def test_a_new_plant_has_no_angle_cached() -> None:
    assert math.isnan(_plant().f[lay.ANGLE])


def test_the_closed_forms_turned_pair_stays_on_its_angle() -> None:
    """The round-rotor closed form (hil.plant.exponential) leaves the end's cos, sin turned
    from the start's (a libm call only every REFRESH-th period): over 400 periods of a
    real emulator at speed they stay within 1e-13 of cos, sin of the angle they are kept
    with (rounding ~1e-16 per interval; a wrong turn would be off by ~p omega h = 0.025)."""
    import numpy as np

    from firmware_model.signals import GateCommand
    from hil.plant.emulator import PlantEmulator
    from hil.plant.exponential import REFRESH
    from hil.plant.params import InverterParams, SensorParams

    emulator = PlantEmulator(MOTOR, InverterParams(u_dc=48.0),
                             SensorParams(current_noise_std=0.0), LoadProfile(),
                             control_period=25e-6, pwm=False, actuation_delay_steps=0,
                             rng=np.random.default_rng(1))
    emulator.start()
    f = emulator.buffers.f
    f[lay.OMEGA] = 150.0
    turned = 0
    differ = 0  # pairs not bit-equal to libm's: the turned ones are really what is kept
    for k in range(400):
        emulator.step(GateCommand(counter=0, vector=(1, 3, 2, 6, 4, 5, 0, 7)[k % 8]))
        th = f[lay.ANGLE]
        assert th == f[lay.THETA]
        p = f[lay.POLES]
        assert abs(f[lay.ANGLE + 1] - math.cos(p * th)) < 1e-13
        assert abs(f[lay.ANGLE + 2] - math.sin(p * th)) < 1e-13
        turned += (k + 1) % REFRESH != 0
        differ += f[lay.ANGLE + 1] != math.cos(p * th) or f[lay.ANGLE + 2] != math.sin(p * th)
    assert emulator.intervals == {"closed_form": 400, "integrator": 0}
    assert turned > 300
    assert differ > 0
