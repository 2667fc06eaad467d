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
