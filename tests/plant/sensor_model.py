"""Test oracle: the current sensors and encoder as a stateful object (noise in blocks).

The plant's emulator computes the same in its step kernel; this is the readable version
the tests compare it with.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from firmware_model.signals import Measurement
from hil.plant.sensors import adc_code, encoder_count

if TYPE_CHECKING:
    import numpy as np

    from hil.plant.params import SensorParams

_NOISE_BLOCK = 8192


class Sensors:
    """Turns true phase currents and rotor angle into ADC codes and encoder counts.

    Noise comes from an injected generator, drawn in blocks so a run is
    reproducible from its seed whatever the caller's step size.

    Examples
    --------
    >>> import numpy as np
    >>> from hil.plant.params import SensorParams
    >>> s = Sensors(SensorParams(current_noise_std=0.0), np.random.default_rng(1))
    >>> s.measure(0, 1.0, -0.5, 0.0)
    Measurement(counter=0, i_a_code=32, i_b_code=-16, encoder_count=0)
    """

    def __init__(self, params: SensorParams, rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self._noise: list[float] = []
        self._noise_pos = 0

    def _normal(self) -> float:
        if self._noise_pos >= len(self._noise):
            self._noise = self._rng.standard_normal(_NOISE_BLOCK).tolist()
            self._noise_pos = 0
        value = self._noise[self._noise_pos]
        self._noise_pos += 1
        return value

    def adc_code(self, current: float) -> int:
        """Quantise a (noisy) current in A to the signed ADC code (rounding, clipped)."""
        p = self.params
        return adc_code(float(current), p.adc_lsb, p.adc_code_min, p.adc_code_max)

    def encoder_count(self, theta: float) -> int:
        """Encoder count 0..counts-1 of the mechanical angle ``theta`` (rad, multi-turn)."""
        return encoder_count(float(theta), self.params.encoder_counts)

    def measure(self, counter: int, i_a: float, i_b: float, theta: float) -> Measurement:
        """Sample the sensors: true phase currents i_a, i_b (A) and angle theta (rad)."""
        sigma = self.params.current_noise_std
        if sigma > 0.0:
            i_a += sigma * self._normal()
            i_b += sigma * self._normal()
        return Measurement(
            counter=counter & 0xFF,
            i_a_code=self.adc_code(i_a),
            i_b_code=self.adc_code(i_b),
            encoder_count=self.encoder_count(theta),
        )
