"""The firmware decodes the centre of an encoder count: no systematic angle bias."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from firmware_model import workspace as _w
from firmware_model.firmware import MpcFirmware
from firmware_model.jit import float_buffer, int_buffer
from hil.plant.sensors import encoder_count

if TYPE_CHECKING:
    from firmware_model.config import FirmwareConfig

N = 65536
COUNT = 2 * math.pi / N


def test_decoded_angle_is_unbiased(mpc_config: FirmwareConfig) -> None:
    ws0, iw0 = MpcFirmware(mpc_config).kernel_state
    rng = np.random.default_rng(7)
    theta = rng.uniform(0.0, 0.4 * math.pi, 20000)  # within half a turn: no wrap ambiguity
    errors = []
    for th in theta.tolist():
        ws, iw = float_buffer(ws0), int_buffer(iw0)
        iw[_w.ENC_LAST] = -1
        iw[_w.ENC_TOTAL] = 0
        decoded = _w.measured_outputs(ws, iw, 0, 0, encoder_count(th, N))[2]
        errors.append(decoded - th)
    e = np.asarray(errors)
    # quantisation error uniform over one count: within +-1/2 count, std count/sqrt(12)
    assert np.max(np.abs(e)) <= 0.5 * COUNT * (1 + 1e-9)
    assert abs(np.std(e) - COUNT / math.sqrt(12)) < 0.02 * COUNT
    # mean within 4 standard errors of zero; the lower edge of the count would give -1/2 count
    assert abs(np.mean(e)) < 4 * COUNT / math.sqrt(12 * e.size)
    assert abs(np.mean(e) - (-0.5 * COUNT)) > 0.4 * COUNT
