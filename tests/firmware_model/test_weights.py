"""Weight design: the designed weights place the poles of the linearised loop."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest

from firmware_model import weights as wd

if TYPE_CHECKING:
    from firmware_model.config import MotorModel

DT = 25e-6


@pytest.mark.parametrize(("omega_n", "zeta"), [(200.0, 1.0), (350.0, 0.7), (100.0, 2.0)])
def test_designed_position_weights_place_the_poles(
    motor: MotorModel, omega_n: float, zeta: float
) -> None:
    w = wd.design_position_weights(motor, DT, omega_n=omega_n, zeta=zeta, w3=5e-6, w4=3e-6)
    # rebuild the loop from the definitions of docs/design/spec.md §1, independently of
    # position_loop()
    c_w = DT * motor.k_t / (2 * motor.j_rotor)
    c_th = DT**2 * motor.k_t / (6 * motor.j_rotor)
    k_w = w.w2 * c_w / w.w3
    k_th = w.w1 * c_th / w.w3
    loop = [1.0, k_w * motor.k_t / motor.j_rotor, k_th * motor.k_t / motor.j_rotor]
    assert loop == pytest.approx([1.0, 2 * zeta * omega_n, omega_n**2], rel=1e-12)
    poles = np.sort_complex(np.roots(loop))
    wanted = np.sort_complex(np.roots([1.0, 2 * zeta * omega_n, omega_n**2]))
    assert poles == pytest.approx(wanted, rel=1e-6)  # a double root is ill-conditioned
    assert wd.position_loop(motor, DT, w) == pytest.approx((omega_n, zeta))
    assert (w.w3, w.w4) == (5e-6, 3e-6)


def test_designed_speed_weights_place_the_pole(motor: MotorModel) -> None:
    w = wd.design_speed_weights(motor, DT, omega_c=1500.0, w3=5e-6, w4=3e-6)
    assert w.w1 == 0.0
    c_w = DT * motor.k_t / (2 * motor.j_rotor)
    assert w.w2 * c_w / w.w3 * motor.k_t / motor.j_rotor == pytest.approx(1500.0)
    assert wd.speed_loop_bandwidth(motor, DT, w) == pytest.approx(1500.0)


def test_paper_readings(motor: MotorModel) -> None:
    si = wd.paper_weights(wd.WeightReading.SI, motor.p)
    el = wd.paper_weights(wd.WeightReading.ELECTRICAL, motor.p)
    assert (si.w1, si.w2, si.w3, si.w4) == (1e4, 2e-4, 5e-6, 3e-6)
    assert el.w1 == pytest.approx(25 * si.w1)
    assert el.w2 == pytest.approx(25 * si.w2)
    assert (el.w3, el.w4) == (si.w3, si.w4)
    _wn_si, zeta_si = wd.position_loop(motor, DT, si)
    _wn_el, zeta_el = wd.position_loop(motor, DT, el)
    assert zeta_si == pytest.approx(0.07, abs=0.01)
    assert zeta_el == pytest.approx(0.33, abs=0.01)
    assert wd.paper_weights(wd.WeightReading.SI, motor.p, speed_variant=True).w1 == 0.0


def test_invalid_design_raises(motor: MotorModel) -> None:
    with pytest.raises(ValueError, match="omega_n"):
        wd.design_position_weights(motor, DT, omega_n=0.0, zeta=1.0, w3=5e-6, w4=3e-6)
    with pytest.raises(ValueError, match="omega_c"):
        wd.design_speed_weights(motor, DT, omega_c=-1.0, w3=5e-6, w4=3e-6)
