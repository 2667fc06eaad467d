"""Frequency-response stimuli of a scenario (``[[scenario.stimuli]]``, a scenario file's
``[[stimuli]]``): what they are, the firmware rows they become, the analysis windows.

==================  ======  ==========================================================
key                 unit    meaning
==================  ======  ==========================================================
``point``           -       ``theta_ref`` (rad), ``omega_ref`` (rad/s), ``i_q_ref`` (A,
                            FOC), ``u_q`` (V, FOC's output) or ``t_load`` (N*m, the plant)
``signal``          -       ``multisine`` (Schroeder phases), ``steps`` (stepped sine),
                            ``sine``, ``chirp`` (linear), ``logchirp``
``amplitude``       point   a sine's amplitude; a multisine's peak; a chirp's amplitude
``offset``          point   operating point (a speed, a held position), ramped in
                            linearly over the first half of ``start_s``
``f_min_hz``        Hz      lowest frequency (``sine``: its frequency)
``f_max_hz``        Hz      highest frequency
``points``          1       log-spaced frequencies (steps, multisine); output bands (chirps)
``start_s``         s       when the stimulus starts (settling of the operating point)
``settle_periods``  1       periods discarded before the analysis (steps: of each
                            frequency, at least ``settle_s``)
``settle_s``        s       steps: least settling time at each frequency
``periods``         1       periods averaged (H1, coherence; at least 2)
``period_s``        s       chirps: one sweep (default ``10 / f_min_hz``)
==================  ======  ==========================================================

Multisines and chirps are periodic (period ``N`` control steps, an integer), so each
period's FFT has no leakage; a stepped sine's frequencies are rounded so that
``periods`` cycles are a whole number of steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from firmware_model import stimulus as fs
from firmware_model.jit import float_buffer

if TYPE_CHECKING:
    from numpy.typing import NDArray

POINTS = ("theta_ref", "omega_ref", "i_q_ref", "t_load", "u_q")
"""Injection points."""
SIGNALS = ("multisine", "steps", "sine", "chirp", "logchirp")
"""Stimulus signals."""
UNITS = {"theta_ref": "rad", "omega_ref": "rad/s", "i_q_ref": "A", "t_load": "N*m",
         "u_q": "V"}
"""The unit of each injection point's amplitude and offset."""
MAX_POINTS = 400


@dataclass(frozen=True, slots=True, kw_only=True)
class Stimulus:
    """One stimulus of a scenario (see the module's table of keys)."""

    point: str
    signal: str = "multisine"
    amplitude: float = 0.0
    offset: float = 0.0
    f_min_hz: float = 10.0
    f_max_hz: float = 1000.0
    points: int = 20
    start_s: float = 0.02
    settle_periods: int = 1
    settle_s: float = 0.01
    periods: int = 4
    period_s: float | None = None

    def __post_init__(self) -> None:
        if self.point not in POINTS:
            raise ValueError(f"point must be one of {', '.join(POINTS)}, got {self.point!r}")
        if self.signal not in SIGNALS:
            raise ValueError(f"signal must be one of {', '.join(SIGNALS)}, got {self.signal!r}")
        if not (math.isfinite(self.amplitude) and math.isfinite(self.offset)):
            raise ValueError("amplitude and offset must be finite")
        if not 0.0 < self.f_min_hz <= self.f_max_hz < 1e6:
            raise ValueError(f"need 0 < f_min_hz <= f_max_hz < 1e6, got {self.f_min_hz!r}, "
                             f"{self.f_max_hz!r}")
        if not 1 <= self.points <= MAX_POINTS:
            raise ValueError(f"points must be 1..{MAX_POINTS}, got {self.points!r}")
        if self.periods < 2:
            raise ValueError(f"periods must be >= 2 (coherence needs averages), got "
                             f"{self.periods!r}")
        if self.settle_periods < 0 or self.settle_s < 0.0 or self.start_s < 0.0:
            raise ValueError("start_s, settle_s and settle_periods must be >= 0")
        if self.period_s is not None and not self.period_s > 0.0:
            raise ValueError(f"period_s must be > 0, got {self.period_s!r}")


@dataclass(frozen=True, slots=True)
class Window:
    """Where one analysis happens: ``periods`` segments of ``n`` steps from step ``i0``,
    evaluated at the DFT bins ``bins`` of a segment (frequency = bin / (n dt))."""

    i0: int
    n: int
    periods: int
    bins: tuple[int, ...]


@dataclass(frozen=True, slots=True)
class Plan:
    """A stimulus laid out on the control period ``dt``: its components (firmware rows,
    :mod:`firmware_model.stimulus`), analysis windows and the steps it needs."""

    stimulus: Stimulus
    dt: float
    rows: tuple[tuple[float, ...], ...]
    windows: tuple[Window, ...]
    end_s: float
    bands: int = 0
    """Chirps: the bins are averaged into this many log-spaced bands (0: none)."""
    component_amplitudes: tuple[tuple[float, float], ...] = field(default=())
    """``(frequency Hz, amplitude)`` of the sine components (for the limits)."""
    simultaneous: bool = True
    """The components act together (multisine) or one after the other (stepped sine)."""

    def frequencies(self) -> NDArray[np.float64]:
        """The frequency of every analysed bin, Hz, in window order."""
        return np.array([b / (w.n * self.dt) for w in self.windows for b in w.bins])

    def steps(self) -> int:
        """Control steps the scenario needs to reach the end of the last window."""
        return math.ceil(self.end_s / self.dt - 1e-9)


def _row(point: float, kind: float, amp: float, f0: float, f1: float,  # noqa: PLR0917
         phase: float, t0: float, t1: float) -> tuple[float, ...]:
    return (point, kind, amp, f0, f1, phase, t0, t1)


def _point_code(point: str) -> float:
    return fs.POINT_NAMES.get(point, -1.0)


def schroeder_phases(n: int) -> NDArray[np.float64]:
    """Schroeder's phases for ``n`` equal-amplitude components (low crest factor)."""
    i = np.arange(1, n + 1)
    return -np.pi * i * (i - 1) / n


def multisine_bins(f_min: float, f_max: float, points: int,
                   dt: float) -> tuple[int, tuple[int, ...]]:
    """The period (steps) and distinct harmonic numbers of a log-spaced multisine.

    The period is the shortest multiple of ``1 / f_min`` on which ``points`` log-spaced
    frequencies between ``f_min`` and ``f_max`` fall on distinct harmonics.
    """
    for cycles in range(1, 64):
        n = round(cycles / (f_min * dt))
        lo, hi = f_min * n * dt, f_max * n * dt
        if hi >= n / 2:
            raise ValueError(f"f_max_hz {f_max!r} is at or above the Nyquist frequency "
                             f"{0.5 / dt:g} Hz of the control period")
        harmonics = np.unique(np.round(np.geomspace(lo, hi, points)).astype(int))
        if len(harmonics) == points:
            return n, tuple(int(h) for h in harmonics)
    raise ValueError(f"{points} log-spaced frequencies do not fit between {f_min!r} and "
                     f"{f_max!r} Hz")


def offset_ramp_s(stim: Stimulus) -> float:
    """How long the offset takes to ramp in, s: the first half of ``start_s``."""
    return 0.5 * stim.start_s


def plan(stim: Stimulus, dt: float) -> Plan:
    """Lay ``stim`` out on the control period ``dt`` (s).

    Raises
    ------
    ValueError
        Frequencies at or above the Nyquist frequency, or that do not fit.
    """
    if stim.f_max_hz >= 0.5 / dt:
        raise ValueError(f"f_max_hz {stim.f_max_hz:g} is at or above the Nyquist frequency "
                         f"{0.5 / dt:g} Hz of the control period")
    code = _point_code(stim.point)
    i_start = math.ceil(stim.start_s / dt - 1e-9)
    t_start = i_start * dt
    rows: list[tuple[float, ...]] = []
    if stim.offset != 0.0:  # ramped in over the first half of the start
        rows.append(_row(code, fs.OFFSET, stim.offset, offset_ramp_s(stim), 0.0, 0.0, 0.0,
                         math.inf))
    if stim.signal == "multisine":
        n, harmonics = multisine_bins(stim.f_min_hz, stim.f_max_hz, stim.points, dt)
        phases = schroeder_phases(len(harmonics))
        t = np.arange(n) * dt
        wave = sum(np.sin(2 * np.pi * h / (n * dt) * t + ph)
                   for h, ph in zip(harmonics, phases, strict=True))
        peak = float(np.max(np.abs(wave)))
        amp = stim.amplitude / peak
        total = stim.settle_periods + stim.periods
        t_end = t_start + total * n * dt
        freqs = [h / (n * dt) for h in harmonics]
        rows += [_row(code, fs.SINE, amp, f, 0.0, float(ph), t_start, t_end)
                 for f, ph in zip(freqs, phases, strict=True)]
        windows = (Window(i_start + stim.settle_periods * n, n, stim.periods, harmonics),)
        return Plan(stim, dt, tuple(rows), windows, t_end,
                    component_amplitudes=tuple((f, amp) for f in freqs))
    if stim.signal in ("chirp", "logchirp"):
        period = stim.period_s if stim.period_s is not None else 10.0 / stim.f_min_hz
        n = max(2, round(period / dt))
        kind = fs.LIN_CHIRP if stim.signal == "chirp" else fs.LOG_CHIRP
        total = stim.settle_periods + stim.periods
        for p in range(total):
            t0 = t_start + p * n * dt
            rows.append(_row(code, kind, stim.amplitude, stim.f_min_hz, stim.f_max_hz, 0.0,
                             t0, t0 + n * dt))
        lo = math.ceil(stim.f_min_hz * n * dt)
        hi = math.floor(stim.f_max_hz * n * dt)
        bins = tuple(range(max(1, lo), hi + 1))
        if len(bins) < stim.points:
            raise ValueError(f"a sweep of {n * dt:g} s has {len(bins)} bins between "
                             f"{stim.f_min_hz:g} and {stim.f_max_hz:g} Hz, fewer than points "
                             f"= {stim.points}: lengthen period_s")
        windows = (Window(i_start + stim.settle_periods * n, n, stim.periods, bins),)
        return Plan(stim, dt, tuple(rows), windows, t_start + total * n * dt,
                    bands=stim.points,
                    component_amplitudes=((stim.f_max_hz, stim.amplitude),))
    # sine, steps: one window of whole cycles per frequency
    freqs = ([stim.f_min_hz] if stim.signal == "sine"
             else list(np.geomspace(stim.f_min_hz, stim.f_max_hz, stim.points)))
    i = i_start
    windows_list: list[Window] = []
    amps: list[tuple[float, float]] = []
    for f in freqs:
        n = max(2, round(1.0 / (f * dt)))  # one cycle, whole steps
        f_exact = 1.0 / (n * dt)
        settle = max(stim.settle_periods, math.ceil(stim.settle_s * f_exact - 1e-9))
        t0 = i * dt
        cycles = settle + stim.periods
        rows.append(_row(code, fs.SINE, stim.amplitude, f_exact, 0.0, 0.0, t0,
                         t0 + cycles * n * dt))
        windows_list.append(Window(i + settle * n, n, stim.periods, (1,)))
        amps.append((f_exact, stim.amplitude))
        i += cycles * n
    return Plan(stim, dt, tuple(rows), tuple(windows_list), i * dt,
                component_amplitudes=tuple(amps), simultaneous=False)


def stimulus_values(rows: tuple[tuple[float, ...], ...], t: NDArray[np.float64],
                    point: str) -> NDArray[np.float64]:
    """What ``rows`` add at ``point`` at the times ``t`` (s), as the firmware computes it
    (its compiled kernel, element by element)."""
    flat = float_buffer(fs.flatten(rows))
    index = {"theta_ref": 0, "omega_ref": 1, "i_q_ref": 2, "u_q": 3}[point]
    return np.array([fs.stimulus_at(flat, 0, len(rows), float(x))[index] for x in t])


def load_table(rows: tuple[tuple[float, ...], ...], dt: float, end_s: float,
               base: Any) -> tuple[tuple[float, float], ...]:
    """The ``t_load`` stimulus plus the ``base`` load profile as a load table (points every
    control period ``dt``, linear between): what the plant's load profile takes."""
    flat = float_buffer(fs.flatten([(fs.THETA_REF, *r[1:]) for r in rows]))
    n = math.ceil(end_s / dt - 1e-9) + 1
    t = np.arange(n) * dt
    values = [fs.stimulus_at(flat, 0, len(rows), float(x))[0] + base.at(float(x)) for x in t]
    return tuple((float(a), float(b)) for a, b in zip(t, values, strict=True))


KEYS = {f.name for f in Stimulus.__dataclass_fields__.values()}


def from_table(data: dict[str, Any]) -> Stimulus:
    """A :class:`Stimulus` from one ``[[stimuli]]`` table.

    Raises
    ------
    ValueError
        Unknown keys, wrong types or values.
    """
    unknown = sorted(set(data) - KEYS)
    if unknown:
        raise ValueError(f"unknown key(s) {', '.join(unknown)} (known: {', '.join(sorted(KEYS))})")
    if "point" not in data:
        raise ValueError("missing key point")
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key in ("point", "signal"):
            if not isinstance(value, str):
                raise ValueError(f"{key}: expected a string, got {value!r}")
        elif key in ("points", "periods", "settle_periods"):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{key}: expected an integer, got {value!r}")
        elif isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{key}: expected a number, got {value!r}")
        kwargs[key] = value if key in ("point", "signal", "points", "periods",
                                       "settle_periods") else float(value)
    return Stimulus(**kwargs)


def to_toml(stim: Stimulus) -> str:
    """One ``[[stimuli]]`` table (what :func:`from_table` reads back)."""
    lines = ["[[stimuli]]"]
    for key in Stimulus.__dataclass_fields__:
        value = getattr(stim, key)
        if value is None:
            continue
        lines.append(f'{key} = "{value}"' if isinstance(value, str) else f"{key} = {value!r}")
    return "\n".join(lines) + "\n"


def scaled(stim: Stimulus, amplitude: float) -> Stimulus:
    """The same stimulus with another amplitude."""
    return replace(stim, amplitude=float(amplitude))
