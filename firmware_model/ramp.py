"""Ramp generator: square-wave acceleration, exactly integrated speed and position.

The reference acceleration is piecewise constant; speed and position are its
closed-form integrals (paper eqs (22)-(23)), so ``reference(t)`` has no
integration error and a ramp ends exactly when the speed reaches its target
(e.g. at ``0.005 + 200/4500`` s for the paper's first move).

Examples
--------
>>> from firmware_model.config import Move, PositionMove, ProfileReset
>>> gen = RampGenerator((Move(start=0.005, omega_target=200.0, alpha=4500.0),))
>>> theta, omega, alpha = gen.reference(0.005 + 200.0 / 4500.0)
>>> round(omega, 9), alpha
(200.0, 0.0)
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from firmware_model.config import Move, PositionMove, ProfileReset
from firmware_model.jit import JIT, float_buffer, kernel

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import NDArray

    from firmware_model.config import ProfileEntry
    from firmware_model.jit import FloatBuffer


class RampGenerator:
    """Position, speed and acceleration references from a list of moves.

    Each :class:`~firmware_model.config.Move` ramps the speed, from its ``start``
    time (s), with ``|alpha|`` (rad/s^2) towards ``omega_target`` (rad/s) and
    holds it there. A move that begins before the previous ramp has finished
    takes over from the speed reached at that instant.

    ==================  ========  ==========================================
    ``reference(t)``    unit      meaning
    ==================  ========  ==========================================
    ``theta_ref``       rad       mechanical position reference
    ``omega_ref``       rad/s     mechanical speed reference
    ``alpha_ref``       rad/s^2   acceleration reference (piecewise constant)
    ==================  ========  ==========================================

    Parameters
    ----------
    moves : sequence of Move
        The profile; sorted by start time internally.
    theta0, omega0 : float
        Initial position (rad) and speed (rad/s) of the reference.
    """

    __slots__ = ("_flat", "_segments")

    def __init__(self, moves: Sequence[ProfileEntry], *, theta0: float = 0.0,
                 omega0: float = 0.0) -> None:
        segments: list[tuple[float, float, float, float]] = [(0.0, theta0, omega0, 0.0)]
        ordered = sorted(moves, key=lambda m: m.start)
        for i, move in enumerate(ordered):
            next_start = ordered[i + 1].start if i + 1 < len(ordered) else math.inf
            if isinstance(move, ProfileReset):
                hold = (move.start, move.theta, move.omega, 0.0)
                if move.start == 0.0 and len(segments) == 1:
                    segments[0] = hold
                else:
                    segments.append(hold)
                continue
            theta_s, omega_s, _ = _evaluate(segments[-1], move.start)
            if isinstance(move, PositionMove):
                segments.extend(seg for seg in position_segments(
                    move.start, theta_s, omega_s, move) if seg[0] <= next_start)
                continue
            delta = move.omega_target - omega_s
            if delta == 0.0:
                segments.append((move.start, theta_s, omega_s, 0.0))
                continue
            alpha = math.copysign(move.alpha, delta)
            end = move.start + abs(delta) / move.alpha
            ramp = (move.start, theta_s, omega_s, alpha)
            segments.append(ramp)
            if end <= next_start:
                theta_e, _, _ = _evaluate(ramp, end)
                segments.append((end, theta_e, move.omega_target, 0.0))
        self._segments = tuple(segments)
        self._flat = float_buffer(v for seg in self._segments for v in seg)

    @property
    def segments(self) -> tuple[tuple[float, float, float, float], ...]:
        """Segments ``(t_start s, theta rad, omega rad/s, alpha rad/s^2)`` in time order."""
        return self._segments

    def reference(self, t: float) -> tuple[float, float, float]:
        """References ``(theta_ref, omega_ref, alpha_ref)`` at time ``t`` (s), exact.

        Before ``t = 0`` the initial state is returned (alpha 0).
        """
        return evaluate_ramp(self._flat, 0, len(self._segments), float(t))

    def references(self, t: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                           NDArray[np.float64]]:
        """``(theta_ref, omega_ref)`` at every instant of ``t`` (s): :meth:`reference`, vectorised.

        Each element equals :meth:`reference` at that instant, bit for bit.
        """
        times = np.asarray(t, dtype=np.float64).ravel()
        if JIT:
            theta, omega = np.empty_like(times), np.empty_like(times)
            evaluate_ramp_many(self._flat, 0, len(self._segments), times, theta, omega)
            return theta, omega
        th_list = [0.0] * times.size
        w_list = [0.0] * times.size
        evaluate_ramp_many(self._flat, 0, len(self._segments), times.tolist(), th_list, w_list)
        return np.asarray(th_list), np.asarray(w_list)


@kernel
def evaluate_ramp(buf: FloatBuffer, off: int, n: int, t: float) -> tuple[float, float, float]:
    """Kernel of :meth:`RampGenerator.reference` over a flat buffer of segments.

    ``buf[off + 4 i : off + 4 i + 4]`` is segment ``i`` as in
    :attr:`RampGenerator.segments` (sorted by start; a handful of entries, so a
    backward scan beats a bisection).
    """
    for i in range(n - 1, -1, -1):
        j = off + 4 * i
        if buf[j] <= t:
            return segment_state(buf[j], buf[j + 1], buf[j + 2], buf[j + 3], t)
    return buf[off + 1], buf[off + 2], 0.0


@kernel
def evaluate_ramp_many(  # noqa: PLR0917  (positional kernel)
    buf: FloatBuffer, off: int, n: int, t: FloatBuffer, theta: FloatBuffer, omega: FloatBuffer
) -> None:
    """:func:`evaluate_ramp` at every ``t[i]``, into ``theta[i]``, ``omega[i]``."""
    for i in range(len(t)):
        th, w, _alpha = evaluate_ramp(buf, off, n, t[i])
        theta[i] = th
        omega[i] = w


@kernel
def segment_state(
    t0: float, theta0: float, omega0: float, alpha: float, t: float
) -> tuple[float, float, float]:
    """Closed-form position, speed, acceleration of a constant-acceleration segment."""
    dt = t - t0
    return theta0 + dt * (omega0 + 0.5 * alpha * dt), omega0 + alpha * dt, alpha


def _evaluate(seg: tuple[float, float, float, float], t: float) -> tuple[float, float, float]:
    t0, theta0, omega0, alpha = seg
    return segment_state(float(t0), float(theta0), float(omega0), float(alpha), float(t))


def position_segments(t0: float, theta0: float, omega0: float,
                      move: PositionMove) -> list[tuple[float, float, float, float]]:
    """Segments ``(t, theta, omega, alpha)`` of a trapezoidal move from ``(theta0, omega0)``
    at ``t0`` to standstill on ``move.theta_target``.

    The direction is the one that does not overshoot (target beyond the stopping distance
    of the initial speed); the peak speed is ``min(omega_max, sqrt(alpha*D + omega0^2/2))``
    (triangle when the limit is not reached); an initial speed above ``omega_max`` is
    first brought down to it. The last segment holds exactly on the target.
    """
    a, vmax, target = move.alpha, move.omega_max, move.theta_target
    dist = target - theta0
    stop = omega0 * abs(omega0) / (2.0 * a)
    if dist == 0.0 and omega0 == 0.0:
        return [(t0, target, 0.0, 0.0)]
    d = 1.0 if dist - stop >= 0.0 else -1.0
    dp = d * dist
    u0 = d * omega0
    vp = math.sqrt(max(0.0, a * dp + 0.5 * u0 * u0))
    segs: list[tuple[float, float, float, float]] = []

    def add(t: float, alpha: float) -> None:
        if segs:
            th, w, _ = segment_state(*segs[-1], t)
        else:
            th, w = theta0, omega0
        segs.append((t, th, w, alpha))

    if vp <= vmax:
        t1 = t0 + max(0.0, (vp - u0) / a)
        add(t0, d * a)
        add(t1, -d * a)
        t_end = t1 + vp / a
    else:
        a1 = a if u0 <= vmax else -a
        t1 = t0 + abs(vmax - u0) / a
        d1 = (vmax * vmax - u0 * u0) / (2.0 * a1)
        dc = max(0.0, dp - d1 - vmax * vmax / (2.0 * a))
        t2 = t1 + dc / vmax
        add(t0, d * a1)
        add(t1, 0.0)
        add(t2, -d * a)
        t_end = t2 + vmax / a
    segs.append((t_end, target, 0.0, 0.0))
    return segs


def paper_moves() -> tuple[Move, ...]:
    """The paper's working cycle (docs/design/spec.md §1): +4500 rad/s^2 to 200 rad/s at 5 ms, back
    at 0.2 s."""
    return (
        Move(start=0.005, omega_target=200.0, alpha=4500.0),
        Move(start=0.2, omega_target=0.0, alpha=4500.0),
    )
