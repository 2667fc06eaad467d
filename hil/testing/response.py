"""Frequency-response measurements under the plugin (``hil_bench.response(...)``) and
their checks in physical units.

>>> # in a test:  r = hil_bench.response("paper_foc.toml", inject="i_q_ref",
>>> #                 measure="i_q", amplitude=2.0, f_min_hz=50, f_max_hz=1000)
>>> #             r.bandwidth_above(500.0); r.phase_margin_above(45.0)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.response.margins import bandwidth_hz, loop_margins
from hil.response.measure import LOOP
from hil.testing.checks import HilAssertionError

if TYPE_CHECKING:
    from pathlib import Path

    from hil.response.estimate import Response
    from hil.response.measure import Measurement


@dataclass(frozen=True, slots=True)
class ResponseRun:
    """One measured response: its responses by signal, the run's folder, the figures
    (``response.json`` content)."""

    name: str
    mode: str
    measurement: Measurement
    artifacts: Path
    figures: dict[str, Any]

    @property
    def responses(self) -> dict[str, Response]:
        """The measured responses by signal (``loop`` for the loop of i_q_ref / u_q)."""
        return self.measurement.responses

    def _signal(self, signal: str | None) -> tuple[str, Response]:
        names = [s for s in self.responses if s != LOOP] or [LOOP]
        name = signal or names[0]
        if name not in self.responses:
            raise KeyError(f"{name!r} was not measured (measured: {', '.join(self.responses)})")
        return name, self.responses[name]

    def _fail(self, check: str, expected: str, measured: str) -> None:
        raise HilAssertionError(f"{check} failed on {self.name} ({self.mode}): expected "
                                f"{expected}, measured {measured}; artefacts: {self.artifacts}")

    def bandwidth_above(self, hz: float, signal: str | None = None) -> None:
        """The -3 dB bandwidth of ``signal`` (default: the first measured) is above ``hz``
        (a gain that never falls below -3 dB in the measured range passes when the range
        reaches beyond ``hz``)."""
        name, r = self._signal(signal)
        bw = bandwidth_hz(r)
        top = float(r.frequency_hz[-1])
        if bw is None and top < hz:
            self._fail(f"bandwidth_above({hz:g} Hz, {name})", f"> {hz:g} Hz",
                       f"no -3 dB point up to {top:g} Hz (measure to a higher f_max_hz)")
        if bw is not None and bw <= hz:
            self._fail(f"bandwidth_above({hz:g} Hz, {name})", f"> {hz:g} Hz", f"{bw:.4g} Hz")

    def phase_margin_above(self, deg: float) -> None:
        """The loop's phase margin (``i_q_ref`` / ``u_q`` injections) is above ``deg``."""
        if LOOP not in self.responses:
            raise KeyError("phase_margin_above needs a loop: inject at i_q_ref or u_q")
        m = loop_margins(self.responses[LOOP])
        pm = m["phase_margin_deg"]
        if pm is None or pm <= deg:
            self._fail(f"phase_margin_above({deg:g} deg)", f"> {deg:g} deg",
                       "no gain crossover in the measured range" if pm is None else
                       f"{pm:.2f} deg at {m['gain_crossover_hz']:.4g} Hz")

    def gain_below(self, db: float, *, above_hz: float = 0.0, signal: str | None = None
                   ) -> None:
        """The gain of ``signal`` stays below ``db`` at every frequency above ``above_hz``."""
        name, r = self._signal(signal)
        sel = r.frequency_hz > above_hz
        if not np.any(sel):
            raise ValueError(f"no measured frequency above {above_hz:g} Hz")
        g = r.gain_db[sel]
        i = int(np.argmax(g))
        if g[i] >= db:
            self._fail(f"gain_below({db:g} dB, above {above_hz:g} Hz, {name})",
                       f"< {db:g} dB", f"{g[i]:.3f} dB at {r.frequency_hz[sel][i]:.4g} Hz")
