"""Clarke/Park transforms and switching states."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_model import transforms as tf

finite = st.floats(-100.0, 100.0)
angles = st.floats(-50.0, 50.0)


@given(finite, finite, angles)
def test_dq_abc_round_trip(d: float, q: float, theta_el: float) -> None:
    a, b, c = tf.dq_to_abc(d, q, theta_el)
    assert a + b + c == pytest.approx(0.0, abs=1e-9)
    d2, q2 = tf.abc_to_dq(a, b, c, theta_el)
    assert d2 == pytest.approx(d, abs=1e-9)
    assert q2 == pytest.approx(q, abs=1e-9)


@given(st.floats(0.1, 50.0), angles)
def test_clarke_is_amplitude_invariant(amplitude: float, phi: float) -> None:
    a = amplitude * math.cos(phi)
    b = amplitude * math.cos(phi - 2 * math.pi / 3)
    c = amplitude * math.cos(phi + 2 * math.pi / 3)
    alpha, beta = tf.clarke(a, b, c)
    assert math.hypot(alpha, beta) == pytest.approx(amplitude, rel=1e-12)
    assert math.atan2(beta, alpha) == pytest.approx(math.atan2(math.sin(phi), math.cos(phi)))


def test_state_index_and_legs_round_trip() -> None:
    for k in range(8):
        assert tf.state_index(*tf.state_legs(k)) == k
    assert tf.state_index(1, 0, 0) == 4
    with pytest.raises(ValueError, match=r"0\.\.7"):
        tf.state_legs(8)


def test_state_voltages_magnitudes() -> None:
    u_dc = 48.0
    volts = tf.state_voltages(u_dc)
    assert volts[0] == (0.0, 0.0)
    assert volts[7] == pytest.approx((0.0, 0.0), abs=1e-12)
    for k in range(1, 7):
        assert math.hypot(*volts[k]) == pytest.approx(2.0 / 3.0 * u_dc)
    # state 4 (100) lies on the alpha axis; opposite states sum to zero
    assert volts[4] == pytest.approx((2.0 / 3.0 * u_dc, 0.0))
    for k in range(1, 7):
        assert volts[k][0] + volts[7 - k][0] == pytest.approx(0.0, abs=1e-12)
        assert volts[k][1] + volts[7 - k][1] == pytest.approx(0.0, abs=1e-12)


def test_commutations() -> None:
    assert tf.commutations(0, 7) == 3
    assert tf.commutations(4, 6) == 1
    assert tf.commutations(5, 5) == 0
