"""Phase-current sensors (white noise, then a signed ADC) and the encoder: the kernels.

The emulator (:mod:`hil.plant.emulator`) adds the noise from its seeded block stream and
calls these; a stateful object model of the same sensors is a test oracle
(``tests/plant/sensor_model.py``).

Examples
--------
>>> adc_code(1.0, 1 / 32, -2048, 2047), adc_code(-100.0, 1 / 32, -2048, 2047)
(32, -2048)
>>> encoder_count(0.0, 65536), encoder_count(-1e-9, 65536)
(0, 65535)
"""

from __future__ import annotations

import math

from firmware_model.jit import kernel

TWO_PI = 2.0 * math.pi


@kernel
def adc_code(current: float, lsb: float, code_min: int, code_max: int) -> int:
    """Signed ADC code of ``current`` (A): rounded to the LSB (A), clipped to the range."""
    code = math.floor(current / lsb + 0.5)
    return min(max(code, code_min), code_max)


@kernel
def encoder_count(theta: float, counts: int) -> int:
    """Encoder count 0..counts-1 of the mechanical angle ``theta`` (rad, multi-turn)."""
    count = math.floor((theta % TWO_PI) / TWO_PI * counts)
    if 0 <= count < counts:  # the usual case: no integer division (``% counts``) needed
        return count
    return count % counts
