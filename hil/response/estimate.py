"""H1 frequency-response estimate and coherence from a run's trace.

Each analysis window of a :class:`~hil.stimuli.stimulus.Plan` is cut into ``periods``
segments of whole periods of the stimulus; their DFTs at the window's bins give the
averaged cross and auto spectra::

    H1 = sum conj(U) Y / sum |U|^2,   coherence = |sum conj(U) Y|^2 / (sum |U|^2 sum |Y|^2)

(no window function: every segment holds whole periods, so there is no leakage). A
chirp's bins are summed into log-spaced bands before the ratio.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from hil.stimuli.stimulus import Plan


@dataclass(frozen=True, slots=True)
class Spectra:
    """Averaged spectra at each analysed frequency: ``s_uu``, ``s_yy`` (real), ``s_uy``."""

    frequency_hz: NDArray[np.float64]
    s_uu: NDArray[np.float64]
    s_yy: NDArray[np.float64]
    s_uy: NDArray[np.complex128]

    @property
    def h1(self) -> NDArray[np.complex128]:
        """The H1 estimate ``S_uy / S_uu``."""
        return self.s_uy / self.s_uu

    @property
    def coherence(self) -> NDArray[np.float64]:
        """Magnitude-squared coherence, 0..1."""
        return np.asarray(np.abs(self.s_uy) ** 2 / (self.s_uu * self.s_yy), dtype=np.float64)


def spectra(plan: Plan, u: NDArray[np.float64], y: NDArray[np.float64]) -> Spectra:
    """The averaged spectra of input ``u`` and output ``y`` (one sample per control step).

    Raises
    ------
    ValueError
        The trace ends before the plan's last window (a run cut short).
    """
    freqs: list[float] = []
    s_uu: list[float] = []
    s_yy: list[float] = []
    s_uy: list[complex] = []
    for w in plan.windows:
        end = w.i0 + w.periods * w.n
        if end > len(u) or end > len(y):
            raise ValueError(f"the trace has {min(len(u), len(y))} steps, the analysis needs "
                             f"{end}")
        seg_u = np.asarray(u[w.i0:end], dtype=np.float64).reshape(w.periods, w.n)
        seg_y = np.asarray(y[w.i0:end], dtype=np.float64).reshape(w.periods, w.n)
        bins = np.asarray(w.bins)
        fu = np.fft.rfft(seg_u, axis=1)[:, bins]
        fy = np.fft.rfft(seg_y, axis=1)[:, bins]
        freqs += list(bins / (w.n * plan.dt))
        s_uu += list(np.sum(np.abs(fu) ** 2, axis=0))
        s_yy += list(np.sum(np.abs(fy) ** 2, axis=0))
        s_uy += list(np.sum(np.conj(fu) * fy, axis=0))
    out = Spectra(np.array(freqs), np.array(s_uu), np.array(s_yy), np.array(s_uy))
    return banded(out, plan.bands) if plan.bands else out


def banded(s: Spectra, bands: int) -> Spectra:
    """``s`` summed into ``bands`` log-spaced bands (each band's frequency: the geometric
    mean of its bins); empty bands are left out."""
    edges = np.geomspace(s.frequency_hz[0], s.frequency_hz[-1] * (1 + 1e-12), bands + 1)
    which = np.clip(np.searchsorted(edges, s.frequency_hz, side="right") - 1, 0, bands - 1)
    f, uu, yy, uy = [], [], [], []
    for b in range(bands):
        sel = which == b
        if not np.any(sel):
            continue
        f.append(float(np.exp(np.mean(np.log(s.frequency_hz[sel])))))
        uu.append(float(np.sum(s.s_uu[sel])))
        yy.append(float(np.sum(s.s_yy[sel])))
        uy.append(complex(np.sum(s.s_uy[sel])))
    return Spectra(np.array(f), np.array(uu), np.array(yy), np.array(uy))


@dataclass(frozen=True, slots=True)
class Response:
    """A measured frequency response: complex ``h`` and ``coherence`` at ``frequency_hz``."""

    frequency_hz: NDArray[np.float64]
    h: NDArray[np.complex128]
    coherence: NDArray[np.float64]

    @property
    def gain_db(self) -> NDArray[np.float64]:
        """``20 log10 |h|``."""
        return np.asarray(20.0 * np.log10(np.abs(self.h)), dtype=np.float64)

    @property
    def phase_deg(self) -> NDArray[np.float64]:
        """The phase of ``h``, unwrapped from the lowest frequency, degrees."""
        return np.asarray(np.degrees(np.unwrap(np.angle(self.h))), dtype=np.float64)


def closed_loop(plan: Plan, total: NDArray[np.float64], measured: NDArray[np.float64]
                ) -> Response:
    """The response from the total signal at the injection point to a measured one (H1)."""
    s = spectra(plan, total, measured)
    return Response(s.frequency_hz, s.h1, s.coherence)


def open_loop(plan: Plan, injected: NDArray[np.float64], after: NDArray[np.float64]
              ) -> Response:
    """The open loop ``L = -(signal before the injection) / (signal after it)`` from the
    injected stimulus ``d`` and the signal after it (before = after - d), each referred to
    ``d`` (H1); the coherence is that of ``d`` and the signal before the injection."""
    before = after - injected
    s_b = spectra(plan, injected, before)
    s_a = spectra(plan, injected, after)
    return Response(s_b.frequency_hz, -s_b.s_uy / s_a.s_uy, s_b.coherence)
