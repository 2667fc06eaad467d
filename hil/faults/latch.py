"""The safe-state latch a run ended in, and the stated bound of the reaction that made it.

Three reactions latch the plant's safe state, each with its own bound (time from a fault's
first affected frame or its injection to the safe state):

==============================  ==========================================================
latch                           stated bound
==============================  ==========================================================
plant watchdog                  ``[timing] watchdog_ticks`` + 1 control periods from the
                                fault's first affected frame (the watchdog counts from the
                                last fresh command; the fault may hit the frame right after
                                it)
firmware safe-state request     ``[link] max_invalid_measurements`` + 1 control periods from
(command ``enable = 0``)        the first invalid measurement frame (the request follows
                                the last of them; real time adds the one-step actuation
                                delay)
protection trip (over-current,  :data:`TRIP_BOUND_PERIODS` control period after the true
over-speed, over-voltage)       state first exceeds the trip's limit (``[safety] i_trip``,
                                ``omega_trip``, ``[dc_link] u_trip``), the crossing taken
                                from the run's true states (the 5 µs samples for currents
                                and speed, the per-step ``u_dc`` column for the DC link),
                                not from the plant's own check; a trip with no crossing in
                                the true states misses its bound
==============================  ==========================================================
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.faults.report import Latch
from hil.plant.params import LatchCause

if TYPE_CHECKING:
    from hil.config import BenchConfig

WATCHDOG_BOUND_EXTRA_PERIODS = 1
"""The watchdog latches ``watchdog_ticks`` periods after the last fresh command; the bound
from a fault's first injection adds one period: the fault may hit the frame right after the
last command the plant applied."""
REQUEST_BOUND_EXTRA_PERIODS = 1
"""The firmware requests the safe state at the ``max_invalid_measurements``-th invalid
measurement; real time applies the request one tick later (actuation delay)."""
TRIP_BOUND_PERIODS = 1
"""A trip is checked after every integration sub-step, so it latches within the control
period in which the true state crosses its limit: the row after it shows the latch."""
_TRIPS = LatchCause.OVER_CURRENT | LatchCause.OVER_SPEED | LatchCause.OVER_VOLTAGE


def watchdog_latch(config: BenchConfig, step: int) -> Latch:
    """The plant watchdog's latch at ``step`` and its stated bound."""
    period = config.control_period
    return Latch(t_s=step * period, cause="plant watchdog (no fresh command)",
                 bound_s=(config.timing.watchdog_ticks + WATCHDOG_BOUND_EXTRA_PERIODS) * period)


def cause_names(cause: LatchCause) -> str:
    """``"over-current, over-voltage"`` for those bits."""
    return ", ".join((c.name or "").lower().replace("_", "-") for c in LatchCause
                     if c and c in cause) or "latch"


def trip_crossing_s(config: BenchConfig, cause: LatchCause, samples: Any,
                    u_dc: Any, period: float) -> float | None:
    """First time the true states exceed a limit of the trips in ``cause`` (None: never).

    Currents: the phase currents of the samples' i_d, i_q at p * theta against
    ``[safety] i_trip``; speed: ``|omega|`` against ``omega_trip``; the DC link: the per-step
    ``u_dc`` column against the over-voltage trip of ``[dc_link]``.
    """
    times: list[float] = []
    safety = config.safety
    if samples is not None and len(samples.t) > 0:
        t = np.asarray(samples.t, dtype=np.float64)
        if cause & LatchCause.OVER_CURRENT and math.isfinite(safety.i_trip):
            th = config.motor.p * np.asarray(samples.theta, dtype=np.float64)
            i_d = np.asarray(samples.i_d, dtype=np.float64)
            i_q = np.asarray(samples.i_q, dtype=np.float64)
            i_alpha = i_d * np.cos(th) - i_q * np.sin(th)
            i_beta = i_d * np.sin(th) + i_q * np.cos(th)
            i_b = -0.5 * i_alpha + 0.5 * math.sqrt(3.0) * i_beta
            peak = np.maximum(np.maximum(np.abs(i_alpha), np.abs(i_b)),
                              np.abs(i_alpha + i_b))
            hit = np.flatnonzero(peak > safety.i_trip)
            if hit.size:
                times.append(float(t[hit[0]]))
        if cause & LatchCause.OVER_SPEED and math.isfinite(safety.omega_trip):
            hit = np.flatnonzero(np.abs(np.asarray(samples.omega)) > safety.omega_trip)
            if hit.size:
                times.append(float(t[hit[0]]))
    u_trip = config.dc_link.u_trip if config.dc_link is not None else math.inf
    if cause & LatchCause.OVER_VOLTAGE and u_dc is not None and math.isfinite(u_trip):
        hit = np.flatnonzero(np.asarray(u_dc, dtype=np.float64) >= u_trip)
        if hit.size:
            # the row holds u_dc at t_k: the link crossed its trip during step k - 1
            times.append(max(0, int(hit[0]) - 1) * period)
    return min(times) if times else None


def first_kept_latch(column: Any) -> int:
    """The first step latched for good (-1: none). A stretch latched for nothing but a
    disable that ends before the run does is a disabled drive the bench enabled again
    (:meth:`~hil.plant.emulator.PlantEmulator.arm_release`), not a trip: skipped."""
    column = np.asarray(column, dtype=np.int64)
    on = column != 0
    starts = np.flatnonzero(on & ~np.r_[False, on[:-1]])
    ends = np.flatnonzero(on & ~np.r_[on[1:], False])  # last step of each latched stretch
    for s, e in zip(starts, ends, strict=True):
        if e + 1 >= column.size or np.any(column[s:e + 1] != int(LatchCause.DISABLE)):
            return int(s)
    return -1


def run_latch(config: BenchConfig, plant: Any, watchdog_step: int,
              samples: Any = None) -> Latch | None:
    """The first latch of a run (``plant``: the trace's columns, ``latch`` and ``u_dc``)
    with its stated bound (module docstring): the watchdog's, the firmware's safe-state
    request, or a protection trip of the plant."""
    period = config.control_period
    column = np.asarray(plant.latch, dtype=np.int64)
    first = first_kept_latch(column)
    if watchdog_step >= 0 and (first < 0 or first >= watchdog_step):
        return watchdog_latch(config, watchdog_step)
    if first < 0:
        return None
    cause = LatchCause(int(column[first]))
    t_s = first * period
    if cause & LatchCause.DISABLE:
        limit = config.link.max_invalid_measurements
        return Latch(t_s=t_s, cause=f"firmware safe-state request (enable = 0 after {limit} "
                     "invalid measurements)",
                     bound_s=(limit + REQUEST_BOUND_EXTRA_PERIODS) * period)
    names = cause_names(cause)
    if cause & _TRIPS:
        cross = trip_crossing_s(config, cause, samples, getattr(plant, "u_dc", None), period)
        return Latch(t_s=t_s, cause=f"plant {names} trip", bound_s=math.inf,
                     deadline_s=(cross + TRIP_BOUND_PERIODS * period
                                 if cross is not None else -math.inf))
    return Latch(t_s=t_s, cause=f"plant {names} trip", bound_s=math.inf)
