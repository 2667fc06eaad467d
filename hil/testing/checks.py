"""Assertion helpers in physical units, with failure messages a drive engineer can act on.

Each check takes a :class:`~hil.testing.result.BenchRun` and raises
:class:`HilAssertionError` (an ``AssertionError``, so pytest reports it as a failed
assertion) whose message says what was expected, what was measured, when (simulated
time), and where the run's artefacts are. They are also methods of ``BenchRun``
(``run.settles_within(...)``).

Signals are the per-step trace columns by name (``theta``, ``omega``, ``i_d``, ``i_q``,
``t_load``, ``theta_ref``, ``omega_ref``, ``omega_hat``, ``t_load_hat``, ...) plus the
derived ``position_error`` (``theta_ref - theta``, rad), ``speed_error``
(``omega_ref - omega``, rad/s), ``current`` (``|i_dq|``, A) and ``load_estimate_error``
(``t_load_hat - t_load``, N*m).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from hil.testing.result import BenchRun

UNITS = {
    "theta": "rad", "theta_ref": "rad", "theta_hat": "rad", "position_error": "rad",
    "omega": "rad/s", "omega_ref": "rad/s", "omega_hat": "rad/s", "speed_error": "rad/s",
    "i_d": "A", "i_q": "A", "current": "A", "i_a_meas": "A", "i_b_meas": "A",
    "t_load": "N*m", "t_load_hat": "N*m", "load_estimate_error": "N*m", "t": "s",
}


class HilAssertionError(AssertionError):
    """A bench check failed; the message holds expected, measured, when and where."""


def unit(name: str) -> str:
    """Unit of a named signal ('' when unknown)."""
    return UNITS.get(name, "")


def _fmt(value: float, name: str) -> str:
    u = unit(name)
    return f"{value:.4g} {u}".rstrip()


def _fail(run: BenchRun, check: str, expected: str, measured: str, when: str) -> None:
    raise HilAssertionError(
        f"{check} failed ({run.mode}, {run.name})\n"
        f"  expected: {expected}\n"
        f"  measured: {measured}\n"
        f"  when:     {when}\n"
        f"  artefacts: {run.artifacts}")


def _window(run: BenchRun, start: float | None, end: float | None) -> tuple[
        NDArray[np.bool_], float, float]:
    t = run.signal("t")
    lo = float(t[0]) if start is None else start
    hi = float(t[-1]) if end is None else end
    sel = (t >= lo - 1e-12) & (t <= hi + 1e-12)
    if not np.any(sel):
        raise HilAssertionError(
            f"no samples between t = {lo:.4g} s and {hi:.4g} s: the run covers "
            f"{float(t[0]):.4g}..{float(t[-1]):.4g} s (artefacts: {run.artifacts})")
    return sel, lo, hi


def stays_within(run: BenchRun, signal: str, *, lo: float | None = None,
                 hi: float | None = None, tol: float | None = None,
                 start: float | None = None, end: float | None = None) -> None:
    """``signal`` stays inside ``[lo, hi]`` (or ``|signal| <= tol``) from ``start`` to
    ``end`` (s)."""
    if tol is not None:
        lo, hi = -tol, tol
    if lo is None and hi is None:
        raise ValueError("give lo and/or hi, or tol")
    sel, t0, t1 = _window(run, start, end)
    t = run.signal("t")[sel]
    x = run.signal(signal)[sel]
    low = -np.inf if lo is None else lo
    high = np.inf if hi is None else hi
    bad = (x < low) | (x > high)
    if np.any(bad):
        i = int(np.argmax(np.where(bad, np.maximum(low - x, x - high), -np.inf)))
        first = int(np.argmax(bad))
        band = (f"|{signal}| <= {_fmt(high, signal)}" if tol is not None
                else f"{_fmt(low, signal)} <= {signal} <= {_fmt(high, signal)}")
        _fail(run, f"stays_within({signal})", f"{band} for {t0:.4f} s <= t <= {t1:.4f} s",
              f"{signal} = {_fmt(float(x[i]), signal)} at t = {float(t[i]):.5f} s (worst); "
              f"{int(np.count_nonzero(bad))} of {x.size} steps outside",
              f"first outside at t = {float(t[first]):.5f} s")


def settles_within(run: BenchRun, signal: str, *, target: float | str, tol: float,
                   after: float, within: float, end: float | None = None) -> None:
    """``signal`` is within ``tol`` of ``target`` from ``after + within`` s on (to ``end``).

    ``target`` is a value in the signal's unit or the name of another signal (e.g.
    ``"theta_ref"``).
    """
    sel, _t0, t1 = _window(run, after, end)
    t = run.signal("t")[sel]
    x = run.signal(signal)[sel]
    ref = run.signal(target)[sel] if isinstance(target, str) else np.full_like(x, target)
    err = np.abs(x - ref)
    outside = err > tol
    target_txt = target if isinstance(target, str) else _fmt(target, signal)
    if not np.any(outside):
        return
    last = int(np.flatnonzero(outside)[-1])
    settled_at = float(t[last + 1]) if last + 1 < t.size else None
    deadline = after + within
    if settled_at is not None and settled_at <= deadline + 1e-12:
        return
    late = t >= deadline - 1e-12
    worst = int(np.argmax(np.where(late, err, -np.inf)))
    when = (f"still outside at the end (t = {t1:.4f} s)" if settled_at is None
            else f"settled only at t = {settled_at:.5f} s, {settled_at - after:.4g} s after "
                 f"{after:.4f} s")
    _fail(run, f"settles_within({signal})",
          f"|{signal} - {target_txt}| <= {_fmt(tol, signal)} from t = {deadline:.4f} s "
          f"({within:.4g} s after {after:.4f} s)",
          f"|{signal} - {target_txt}| = {_fmt(float(err[worst]), signal)} at "
          f"t = {float(t[worst]):.5f} s", when)


def overshoot_below(run: BenchRun, signal: str, *, target: float, limit: float,
                    start: float | None = None, end: float | None = None) -> None:
    """``signal`` goes at most ``limit`` past ``target`` (in the direction of travel)."""
    sel, t0, t1 = _window(run, start, end)
    t = run.signal("t")[sel]
    x = run.signal(signal)[sel]
    direction = 1.0 if target >= float(x[0]) else -1.0
    over = direction * (x - target)
    i = int(np.argmax(over))
    if over[i] > limit:
        _fail(run, f"overshoot_below({signal})",
              f"overshoot past {_fmt(target, signal)} <= {_fmt(limit, signal)} "
              f"for {t0:.4f} s <= t <= {t1:.4f} s",
              f"overshoot {_fmt(float(over[i]), signal)} ({signal} = "
              f"{_fmt(float(x[i]), signal)})", f"at t = {float(t[i]):.5f} s")


def reaches_safe_state_within(run: BenchRun, seconds: float, *, after: float) -> None:
    """The power stage is off or shorted (the drive no longer drives it) within ``seconds``
    of ``after``: the drive left its running states, or the plant latched its safe state."""
    reached = run.safe_state_time(after)
    if reached is None:
        _fail(run, "reaches_safe_state_within", f"safe state within {seconds:.4g} s of "
              f"t = {after:.4f} s", f"never reached (drive: {run.drive_summary()})",
              f"up to the end of the run (t = {float(run.signal('t')[-1]):.4f} s)")
        return
    if reached - after > seconds + 1e-12:
        _fail(run, "reaches_safe_state_within",
              f"safe state within {seconds:.4g} s of t = {after:.4f} s",
              f"reached after {reached - after:.4g} s", f"at t = {reached:.5f} s")


def no_deadline_misses(run: BenchRun) -> None:
    """No command missed its tick (real time); lockstep and offline have no deadlines."""
    if run.timing is None:
        return
    misses = int(run.timing.get("deadline_misses", 0))
    if misses:
        _fail(run, "no_deadline_misses", "0 deadline misses",
              f"{misses} of {run.timing.get('cycles')} cycles missed their tick "
              f"(latency p99 {run.timing['latency_us']['p99']:.0f} µs)",
              "over the whole run (timing.json)")


def metric_below(run: BenchRun, key: str, limit: float) -> None:
    """``metrics.json[key]`` is at most ``limit`` (keys carry their unit)."""
    value = run.metrics.get(key)
    if value is None or not value <= limit:
        _fail(run, f"metric_below({key})", f"{key} <= {limit:.4g}", f"{key} = {value}",
              f"over t = 0..{run.metrics.get('sim_time_s')} s (metrics.json)")
