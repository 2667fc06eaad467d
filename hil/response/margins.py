"""Figures of a measured response: bandwidth, peak, gain and phase margins.

Crossings are interpolated linearly in ``log f`` between the two measured frequencies
around them; a crossing outside the measured range is ``None`` (not extrapolated).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from hil.response.estimate import Response

BANDWIDTH_DB = -3.0
"""The closed-loop bandwidth is where the gain first falls below this, dB."""


def first_crossing(f: NDArray[np.float64], v: NDArray[np.float64], level: float
                   ) -> float | None:
    """The first frequency at which ``v`` goes from above ``level`` to at or below it
    (log-f interpolation), or None."""
    for i in range(1, len(f)):
        if v[i - 1] > level >= v[i]:
            x0, x1 = math.log(f[i - 1]), math.log(f[i])
            frac = (v[i - 1] - level) / (v[i - 1] - v[i])
            return math.exp(x0 + frac * (x1 - x0))
    return None


def _at(f: NDArray[np.float64], v: NDArray[np.float64], f0: float) -> float:
    return float(np.interp(math.log(f0), np.log(f), v))


def bandwidth_hz(response: Response) -> float | None:
    """Where the closed-loop gain first falls below -3 dB (None: not in the range)."""
    return first_crossing(response.frequency_hz, response.gain_db, BANDWIDTH_DB)


def summary(response: Response) -> dict[str, Any]:
    """``bandwidth_hz``, ``peak_gain_db``, ``peak_frequency_hz`` and the lowest coherence."""
    g = response.gain_db
    i = int(np.argmax(g))
    return {"bandwidth_hz": bandwidth_hz(response), "peak_gain_db": float(g[i]),
            "peak_frequency_hz": float(response.frequency_hz[i]),
            "coherence_min": float(np.min(response.coherence))}


def loop_margins(loop: Response) -> dict[str, Any]:
    """Gain and phase margins of an open loop ``L``: ``phase_margin_deg`` at the gain
    crossover (``|L|`` = 0 dB, ``gain_crossover_hz``), ``gain_margin_db`` at the phase
    crossover (phase -180 deg, ``phase_crossover_hz``); None where no crossing was
    measured."""
    f = loop.frequency_hz
    g = loop.gain_db
    ph = loop.phase_deg
    # the unwrapped phase starts at the branch of the lowest frequency: refer it to (-360, 0]
    ph = ph - 360.0 * math.ceil(ph[0] / 360.0)
    f_c = first_crossing(f, g, 0.0)
    f_180 = first_crossing(f, ph, -180.0)
    return {
        "gain_crossover_hz": f_c,
        "phase_margin_deg": None if f_c is None else 180.0 + _at(f, ph, f_c),
        "phase_crossover_hz": f_180,
        "gain_margin_db": None if f_180 is None else -_at(f, g, f_180),
    }
