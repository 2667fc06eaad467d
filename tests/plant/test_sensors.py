"""Sensor model: ADC quantisation and clipping, encoder wrap, reproducible noise."""

from __future__ import annotations

import math

import numpy as np
from sensor_model import Sensors

from hil.plant.params import SensorParams


def test_adc_rounds_to_lsb_and_clips_at_full_scale() -> None:
    s = Sensors(SensorParams(current_noise_std=0.0), np.random.default_rng(0))
    assert s.adc_code(1.0) == 32
    assert s.adc_code(1.0 / 64 + 1e-9) == 1
    assert s.adc_code(-1.0 / 64 - 1e-9) == -1
    assert s.adc_code(100.0) == 2047
    assert s.adc_code(-100.0) == -2048


def test_encoder_wraps_every_mechanical_revolution() -> None:
    s = Sensors(SensorParams(), np.random.default_rng(0))
    assert s.encoder_count(0.0) == 0
    assert s.encoder_count(math.pi) == 32768
    assert s.encoder_count(2 * math.pi + 1e-9) == 0
    assert s.encoder_count(-1e-9) == 65535
    assert s.encoder_count(5 * 2 * math.pi + math.pi / 2) == 16384


def test_noise_is_reproducible_from_the_seed_and_has_the_configured_sigma() -> None:
    a = Sensors(SensorParams(current_noise_std=0.05), np.random.default_rng(42))
    b = Sensors(SensorParams(current_noise_std=0.05), np.random.default_rng(42))
    ma = [a.measure(k, 3.0, -1.0, 0.0) for k in range(20000)]
    mb = [b.measure(k, 3.0, -1.0, 0.0) for k in range(20000)]
    assert ma == mb
    codes = np.array([m.i_a_code for m in ma]) / 32.0
    assert abs(codes.mean() - 3.0) < 0.01
    assert 0.04 < codes.std() < 0.06
    assert ma[256].counter == 0  # 8-bit sequence counter wraps
