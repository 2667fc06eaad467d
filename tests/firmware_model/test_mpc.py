"""FCS-MPC: argmin of cost (17), current limit, fallback, 000/111 choice."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import pytest
import reference_mpc as reference

from firmware_model import mpc
from firmware_model.predictor import model_params
from firmware_model.weights import WeightReading, paper_weights

if TYPE_CHECKING:
    from firmware_model.config import MotorModel

DT = 25e-6
U_DC = 48.0


def _random_case(rng: np.random.Generator) -> tuple[tuple[float, ...], tuple[float, float, float]]:
    x = (
        float(rng.normal(0, 2)),
        float(rng.normal(0, 15)),
        float(rng.uniform(-250, 250)),
        float(rng.uniform(-40, 40)),
        float(rng.normal(0, 0.3)),
    )
    refs = (
        x[3] + float(rng.normal(0, 1e-3)),
        x[2] + float(rng.normal(0, 1.0)),
        float(rng.choice([-4500.0, 0.0, 4500.0])),
    )
    return x, refs


def test_position_returns_argmin_of_independent_cost(motor: MotorModel) -> None:
    rng = np.random.default_rng(0)
    mp = model_params(motor, DT)
    w = paper_weights(WeightReading.ELECTRICAL, motor.p)
    weights = (w.w1, w.w2, w.w3, w.w4)
    for _ in range(500):
        x, refs = _random_case(rng)
        prev = int(rng.integers(0, 8))
        vector, cost = mpc.select_position(x, refs, prev, mp, weights, 40.0, U_DC)  # type: ignore[arg-type]
        g, i2 = reference.candidate_costs(np.array(x), refs, weights, motor, DT, U_DC)
        g = np.where(i2 > 40.0**2, np.inf, g)
        assert g[0] == pytest.approx(g[7], rel=1e-12)
        assert cost == pytest.approx(g.min(), rel=1e-9)
        assert g[vector] == pytest.approx(g.min(), rel=1e-9)


def test_speed_variant_returns_argmin(motor: MotorModel) -> None:
    rng = np.random.default_rng(1)
    mp = model_params(motor, DT)
    w = paper_weights(WeightReading.ELECTRICAL, motor.p, speed_variant=True)
    for _ in range(300):
        x, (_th, omega_ref, alpha_ref) = _random_case(rng)
        vector, cost = mpc.select_speed(
            x,
            (omega_ref, alpha_ref),
            0,
            mp,
            (w.w2, w.w3, w.w4),
            40.0,
            U_DC,  # type: ignore[arg-type]
        )
        g, i2 = reference.candidate_costs(
            np.array(x), (0.0, omega_ref, alpha_ref), (0.0, w.w2, w.w3, w.w4), motor, DT, U_DC
        )
        g = np.where(i2 > 40.0**2, np.inf, g)
        assert cost == pytest.approx(g.min(), rel=1e-9)
        assert g[vector] == pytest.approx(g.min(), rel=1e-9)


def test_never_exceeds_i_max_while_a_vector_is_feasible(motor: MotorModel) -> None:
    rng = np.random.default_rng(2)
    mp = model_params(motor, DT)
    w = paper_weights(WeightReading.ELECTRICAL, motor.p)
    weights = (w.w1, w.w2, w.w3, w.w4)
    checked = 0
    for _ in range(500):
        ang = rng.uniform(0, 2 * math.pi)
        mag = rng.uniform(38.0, 41.0)
        x = (
            mag * math.cos(ang),
            mag * math.sin(ang),
            float(rng.uniform(-200, 200)),
            float(rng.uniform(-5, 5)),
            0.0,
        )
        # a reference far away pushes towards more current
        refs = (x[3] + 1.0, x[2] + 100.0, 4500.0)
        vector, cost = mpc.select_position(x, refs, 0, mp, weights, 40.0, U_DC)
        _g, i2 = reference.candidate_costs(np.array(x), refs, weights, motor, DT, U_DC)
        if (i2 <= 40.0**2).any():
            checked += 1
            assert i2[vector] <= 40.0**2
            assert math.isfinite(cost)
    assert checked > 100


def test_fallback_picks_smallest_current_when_none_is_feasible(motor: MotorModel) -> None:
    mp = model_params(motor, DT)
    x = (10.0, 60.0, 100.0, 0.0, 0.0)
    vector, cost = mpc.select_position(x, (0.0, 0.0, 0.0), 0, mp, (1.0, 1.0, 1.0, 1.0), 40.0, U_DC)
    _g, i2 = reference.candidate_costs(np.array(x), (0, 0, 0), (1, 1, 1, 1), motor, DT, U_DC)
    assert (i2 > 40.0**2).all()
    assert cost == math.inf
    assert i2[vector] == pytest.approx(i2.min())
    assert vector not in (0, 7)  # an active vector reduces |i| faster than zero
    v2, c2 = mpc.select_speed(x, (0.0, 0.0), 0, mp, (1.0, 1.0, 1.0), 40.0, U_DC)
    assert (v2, c2) == (vector, math.inf)


@pytest.mark.parametrize(
    ("prev", "expected"), [(0, 0), (1, 0), (2, 0), (4, 0), (3, 7), (5, 7), (6, 7), (7, 7)]
)
def test_zero_vector_by_fewest_commutations(motor: MotorModel, prev: int, expected: int) -> None:
    mp = model_params(motor, DT)
    x = (0.0, 0.0, 0.0, 0.0, 0.0)
    vector, cost = mpc.select_position(
        x, (0.0, 0.0, 0.0), prev, mp, (1e4, 2e-4, 5e-6, 3e-6), 40.0, U_DC
    )
    assert vector == expected
    assert cost == 0.0
    assert bin(prev ^ vector).count("1") <= 1


def test_candidate_voltages_are_rotated_inverter_vectors(motor: MotorModel) -> None:
    mp = model_params(motor, DT)
    cands = mpc.candidate_dq_voltages(0.3, 150.0, mp, U_DC)
    assert len(cands) == 7
    assert cands[0] == (0.0, 0.0)
    for u_d, u_q in cands[1:]:
        assert math.hypot(u_d, u_q) == pytest.approx(2.0 / 3.0 * U_DC)
