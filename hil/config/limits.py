"""The limits every bench config obeys, and the checks a command-line value shares with
the file's keys (``--duration``, ``--time-scale``)."""

from __future__ import annotations

import math

from hil.errors import ConfigError
from hil.inputs import MAX_TOML_BYTES

MAX_STEPS = 4_000_000
"""Most control steps a run may have (100 s of the paper's 25 µs cycle).

Memory does not grow with the run (traces are streamed to disk in chunks), but the node
files do: about 430 bytes per MPC step (rows, 5 µs samples, firmware record, timing),
so the limit is ~1.7 GB of node files plus the outputs."""

MAX_CONFIG_BYTES = MAX_TOML_BYTES
"""Largest config file read (1 MiB): a bigger one is not a bench config."""

MAGNITUDE_LIMIT = 1e12
"""Every number of a config is finite with ``|x| <= MAGNITUDE_LIMIT`` and, if not 0,
``|x| >= 1 / MAGNITUDE_LIMIT ** 2`` (1e-24): keys without a physical range of their own
still cannot carry 1e300 or 1e-300. Physical parameters have tighter ranges (below)."""

INT_LIMIT = 2**53
"""Largest integer a config key takes without a range of its own."""

SEED_MAX = 2**32 - 1
"""Seeds are 32-bit: the BenchControl frame carries them."""

TIME_SCALE_RANGE = (1e-3, 1e5)
"""Real-time scale (wall period / control period): 1e5 makes one 25 µs step 2.5 s."""

TORQUE_LIMIT = 1e4
"""Largest load torque (N*m) a scenario may name."""


def check_range(name: str, value: float, bounds: tuple[float, float]) -> float:
    """``value`` if it is a finite number within ``bounds`` (inclusive), else ConfigError."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{name}: expected a number, got {value!r}")
    lo, hi = bounds
    if not math.isfinite(value):
        raise ConfigError(f"{name}: must be finite, got {value!r}")
    if not lo <= value <= hi:
        raise ConfigError(f"{name}: must be in {lo:g}..{hi:g}, got {value!r}")
    return float(value)


def check_duration(name: str, duration: float, control_period: float) -> int:
    """The number of control steps of ``duration`` (s); ConfigError unless 1..MAX_STEPS.

    Checked before anything is allocated for the run.
    """
    if isinstance(duration, bool) or not isinstance(duration, int | float):
        raise ConfigError(f"{name}: expected a number of seconds, got {duration!r}")
    if not math.isfinite(duration) or duration <= 0.0:
        raise ConfigError(f"{name}: must be a finite duration > 0 s, got {duration!r}")
    steps = duration / control_period
    if round(steps) < 1:
        raise ConfigError(
            f"{name}: {duration!r} s is less than one control period "
            f"({control_period * 1e6:g} µs)")
    if steps > MAX_STEPS:
        raise ConfigError(
            f"{name}: {duration!r} s needs {steps:.3g} control steps of "
            f"{control_period * 1e6:g} µs, more than the limit of {MAX_STEPS} "
            f"({MAX_STEPS * control_period:g} s; node files ~430 bytes per step)")
    return round(steps)
