"""SVPWM duty codes and the FOC firmware."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_model.config import ControllerKind, FirmwareConfig, MotorModel
from firmware_model.firmware import build_firmware
from firmware_model.foc import FocFirmware
from firmware_model.ramp import paper_moves
from firmware_model.signals import DUTY_CODE_MAX, Measurement, PwmCommand
from firmware_model.svpwm import duties, mean_voltage, modulate

U_DC = 48.0


def test_duties_in_range_and_mean_voltage_reproduced() -> None:
    """Within the linear range the mean alpha-beta voltage equals the request to quantisation."""
    rng = np.random.default_rng(0)
    lsb_v = U_DC / DUTY_CODE_MAX
    for _ in range(2000):
        mag = rng.uniform(0.0, U_DC / math.sqrt(3.0))
        ang = rng.uniform(-math.pi, math.pi)
        u_a, u_b = mag * math.cos(ang), mag * math.sin(ang)
        codes = modulate(u_a, u_b, U_DC)
        assert all(0 <= c <= DUTY_CODE_MAX for c in codes)
        assert all(isinstance(c, int) for c in codes)
        m_a, m_b = mean_voltage(codes, U_DC)
        # each code is off by <= 1/2 LSB: the alpha-beta error is bounded by one LSB of u_dc
        assert math.hypot(m_a - u_a, m_b - u_b) <= lsb_v


def test_mean_voltage_of_the_switching_pattern() -> None:
    """Integrate the centre-aligned pattern itself: leg x high on [(1-d)T/2, (1+d)T/2]."""
    codes = modulate(8.0, -5.0, U_DC)
    d = np.array(codes) / DUTY_CODE_MAX
    t = (np.arange(100000) + 0.5) / 100000  # one period, T = 1
    legs = (np.abs(t[:, None] - 0.5) <= d[None, :] / 2).astype(float) * U_DC
    u_n = legs - legs.mean(axis=1, keepdims=True)
    u_alpha = (2 * u_n[:, 0] - u_n[:, 1] - u_n[:, 2]) / 3
    u_beta = (u_n[:, 1] - u_n[:, 2]) / math.sqrt(3)
    assert (u_alpha.mean(), u_beta.mean()) == pytest.approx(mean_voltage(codes, U_DC), abs=2e-3)
    # the period starts and ends in the zero vector 000
    assert legs[0].sum() == 0.0
    assert legs[-1].sum() == 0.0


def test_overmodulation_is_clamped() -> None:
    d = duties(100.0, 0.0, U_DC)
    assert all(0.0 <= x <= 1.0 for x in d)
    assert all(0 <= c <= DUTY_CODE_MAX for c in modulate(-100.0, 70.0, U_DC))


def _foc_config(motor: MotorModel, **kw: object) -> FirmwareConfig:
    return FirmwareConfig(kind=ControllerKind.FOC, motor=motor, moves=paper_moves(), **kw)  # type: ignore[arg-type]


def test_foc_first_step_and_counter(motor: MotorModel) -> None:
    fw = build_firmware(_foc_config(motor))
    assert isinstance(fw, FocFirmware)
    cmd = fw.step(Measurement(counter=42, i_a_code=0, i_b_code=0, encoder_count=0))
    assert isinstance(cmd, PwmCommand)
    assert cmd.counter == 42
    assert math.isnan(fw.log.cost)
    assert fw.log.theta_ref == 0.0


@pytest.mark.parametrize("delay", [0, 1])
def test_foc_closed_loop_tracks_the_ramp(motor: MotorModel, plant_factory, delay: int) -> None:  # type: ignore[no-untyped-def]
    """FOC on the test plant (PWM averaged: the plant holds the mean voltage per period)."""
    fw = build_firmware(_foc_config(motor, actuation_delay_steps=delay))
    dt = fw.config.control_period
    plant = plant_factory(dt, noise=0.05, substeps=10)
    errs = []
    applied = modulate(0.0, 0.0, U_DC)
    for _ in range(round(0.08 / dt)):
        theta_k = plant.x[3]
        cmd = fw.step(plant.measure())
        assert isinstance(cmd, PwmCommand)
        codes = (cmd.duty_a_code, cmd.duty_b_code, cmd.duty_c_code)
        assert all(0 <= c <= DUTY_CODE_MAX for c in codes)
        assert math.isnan(fw.log.t_load_hat)
        errs.append(fw.log.theta_ref - theta_k)
        if delay == 0:
            applied = codes
        plant.advance(*mean_voltage(applied, U_DC))
        applied = codes
        assert abs(plant.x[0]) < 41
        assert abs(plant.x[1]) < 41
    assert plant.x[2] == pytest.approx(200.0, abs=2.0)
    assert np.sqrt(np.mean(np.square(errs))) < 2e-3
