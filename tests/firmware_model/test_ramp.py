"""Ramp generator: exact integration, slope limit, ramp end."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model.config import Move
from firmware_model.ramp import RampGenerator, paper_moves


def test_paper_ramp_ends_exactly_at_target() -> None:
    gen = RampGenerator(paper_moves())
    t_end = 0.005 + 200.0 / 4500.0
    assert gen.reference(t_end)[1] == pytest.approx(200.0, abs=1e-9)
    assert gen.reference(t_end)[2] == 0.0
    assert gen.reference(t_end - 1e-9)[2] == 4500.0
    assert gen.reference(0.2 + 200.0 / 4500.0)[1] == pytest.approx(0.0, abs=1e-9)
    assert gen.reference(0.3) == pytest.approx(gen.reference(0.35))


def test_ramp_integrates_exactly() -> None:
    gen = RampGenerator(paper_moves())
    dt = 1e-6
    t = np.arange(0.0, 0.35, dt)
    refs = np.array([gen.reference(float(tt)) for tt in t])
    theta, omega, alpha = refs.T
    # trapezoidal integration of alpha reproduces omega, of omega reproduces theta
    omega_int = np.concatenate(([0.0], np.cumsum(0.5 * (alpha[1:] + alpha[:-1]) * dt)))
    theta_int = np.concatenate(([0.0], np.cumsum(0.5 * (omega[1:] + omega[:-1]) * dt)))
    # alpha jumps inside one dt cost at most 4500 * dt per jump
    assert np.max(np.abs(omega_int - omega)) < 4 * 4500.0 * dt
    assert np.max(np.abs(theta_int - theta)) < 1e-6


def test_slope_limit_and_bounds() -> None:
    gen = RampGenerator(paper_moves())
    t = np.linspace(0.0, 0.35, 20001)
    refs = np.array([gen.reference(float(tt)) for tt in t])
    assert np.max(np.abs(refs[:, 2])) <= 4500.0
    assert np.max(np.abs(np.diff(refs[:, 1]) / np.diff(t))) <= 4500.0 * (1 + 1e-9)
    assert refs[:, 1].min() >= -1e-9
    assert refs[:, 1].max() <= 200.0 + 1e-9


def test_move_interrupting_a_ramp_takes_over() -> None:
    gen = RampGenerator(
        (
            Move(start=0.0, omega_target=100.0, alpha=1000.0),
            Move(start=0.05, omega_target=0.0, alpha=1000.0),
        )
    )
    _theta, omega, alpha = gen.reference(0.05)
    assert omega == pytest.approx(50.0)
    assert alpha == -1000.0
    assert gen.reference(0.1)[1] == pytest.approx(0.0, abs=1e-9)
    assert gen.reference(0.2)[0] == pytest.approx(2 * 0.5 * 1000.0 * 0.05**2)
