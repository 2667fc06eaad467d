"""Sensor decoding: ADC codes to alpha-beta, encoder unwrapping."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_model.sensors import EncoderUnwrapper, currents_alpha_beta
from firmware_model.transforms import clarke


@given(st.integers(-2048, 2047), st.integers(-2048, 2047))
def test_currents_alpha_beta_is_clarke_with_zero_sum(code_a: int, code_b: int) -> None:
    lsb = 1.0 / 32.0
    i_a, i_b = code_a * lsb, code_b * lsb
    expected = clarke(i_a, i_b, -i_a - i_b)
    assert currents_alpha_beta(code_a, code_b, lsb) == pytest.approx(expected, abs=1e-12)


@given(st.lists(st.integers(-30000, 30000), min_size=1, max_size=200))
def test_unwrapper_follows_a_multi_turn_path(steps: list[int]) -> None:
    n = 65536
    enc = EncoderUnwrapper(n)
    total = 1000
    assert enc.update(total % n) == total
    for s in steps:
        total += s
        assert enc.update(total % n) == total
    assert enc.radians_per_count == pytest.approx(2 * math.pi / n)


def test_first_reading_is_centred_and_reset_forgets() -> None:
    enc = EncoderUnwrapper(65536)
    assert enc.update(40000) == 40000 - 65536
    enc.reset()
    assert enc.update(5) == 5
    with pytest.raises(ValueError, match="counts_per_rev"):
        EncoderUnwrapper(1)
