"""What the encoder's counts can tell about the load after a step: a bound for any observer.

For a run's closed loop as it ran: which constant loads after a step are consistent with
every encoder count the firmware received? Posed generously:

- the step's time is known exactly, and so is the load before it;
- the mechanical model is exact (the plant's ``J`` and ``B``);
- the electrical torque is ``k_t i_q`` from the *measured* currents; each count is widened
  by the angle error that the measured current's error makes over the window (its part
  that an angle and speed error at the window's start cannot take up), or by nothing
  (``exact_torque``: the plant's true current).

Only the rotor's angle and speed at the window's start are unknown. A load error ``delta``
(N*m, acting from the step) moves the angle by ``delta * h(t)``, a speed error ``b`` by
``b * g(t)``, an angle error ``a`` by ``a``. Each count ``n_k`` says
``n_k q - s <= theta_k + a + b g_k + delta h_k < (n_k + 1) q + s`` (``q`` one count, ``s``
the widening, rad). The ``delta`` for which some ``(a, b)`` satisfies every count form an
interval that contains 0. A load inside it explains every count as well as the true one
does, so no observer can promise a narrower error at that instant.

=============  ======  ==========================================
quantity       unit    meaning
=============  ======  ==========================================
``t_step``     s       instant of the load step
``tau``        s       time after the step the counts reach up to
``history``    s       counts before the step used too
``below``      N*m     largest feasible load error under the truth (<= 0)
``above``      N*m     largest feasible load error over the truth (>= 0)
=============  ======  ==========================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from hil.plant.emulator import PlantLog
    from hil.plant.params import PmsmParams

_SPEED_RANGE = 50.0
"""rad/s: the speed errors searched, far beyond any the counts leave open."""
_LOAD_RANGE = 2.0
"""N*m: the largest load error searched for."""


@dataclass(frozen=True, slots=True)
class FeasibleLoad:
    """The load errors every count admits ``tau`` after the step at ``t_step`` (units above)."""

    t_step: float
    step: float
    tau: float
    below: float
    above: float

    @property
    def half_width(self) -> float:
        """The larger side, N*m."""
        return max(-self.below, self.above)


def _min_spread(lo: NDArray[np.float64], hi: NDArray[np.float64],
                g: NDArray[np.float64]) -> float:
    """min over b of max(lo - b g) - min(hi - b g): <= 0 iff some (a, b) fits every count.

    Convex and piecewise linear in b: golden-section search."""
    def spread(b: float) -> float:
        return float(np.max(lo - b * g) - np.min(hi - b * g))

    x0, x1 = -_SPEED_RANGE, _SPEED_RANGE
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = x1 - ratio * (x1 - x0), x0 + ratio * (x1 - x0)
    fc, fd = spread(c), spread(d)
    for _ in range(120):
        if fc <= 0.0 or fd <= 0.0:
            break
        if fc < fd:
            x1, d, fd = d, c, fc
            c = x1 - ratio * (x1 - x0)
            fc = spread(c)
        else:
            x0, c, fc = c, d, fd
            d = x0 + ratio * (x1 - x0)
            fd = spread(d)
    return min(fc, fd)


def feasible_interval(theta: NDArray[np.float64], counts: NDArray[np.int64], q: float,
                      g: NDArray[np.float64], h: NDArray[np.float64], *,
                      slack: float = 0.0) -> tuple[float, float]:
    """The load errors (N*m) that keep every count, as (below, above) the truth.

    ``theta`` true angles (rad), ``counts`` the unwrapped counts, ``g`` and ``h`` the
    angle per unit speed error and per unit load error at those instants, ``slack`` the
    widening of every count (rad). Raises ValueError when the counts contradict the
    trajectory itself (a load error of 0 does not fit them)."""
    base_lo = counts * q - theta - slack
    base_hi = (counts + 1) * q - theta + slack

    def fits(delta: float) -> bool:
        return _min_spread(base_lo - delta * h, base_hi - delta * h, g) <= 1e-15

    if not fits(0.0):
        raise ValueError("the counts contradict the trajectory they are checked against")
    out = []
    for sign in (-1.0, 1.0):
        inside, outside = 0.0, sign * _LOAD_RANGE
        if fits(outside):
            out.append(outside)
            continue
        for _ in range(50):
            mid = 0.5 * (inside + outside)
            if fits(mid):
                inside = mid
            else:
                outside = mid
        out.append(inside)
    return out[0], out[1]


def measured_i_q(plant: PlantLog, theta_el: NDArray[np.float64]) -> NDArray[np.float64]:
    """q current (A) from the measured phase currents at every control step, Park at the
    electrical angles ``theta_el`` (rad): the array form of the firmware's
    (:func:`firmware_model.sensors.currents_alpha_beta`, then Park)."""
    i_a = np.asarray(plant.i_a_meas, dtype=np.float64)
    i_b = np.asarray(plant.i_b_meas, dtype=np.float64)
    i_beta = (i_a + 2.0 * i_b) / math.sqrt(3.0)
    return np.asarray(-i_a * np.sin(theta_el) + i_beta * np.cos(theta_el))


def torque_error(motor: PmsmParams, plant: PlantLog) -> NDArray[np.float64]:
    """k_t (i_q measured - i_q true) at every control step, N*m: what a torque computed
    from the measured currents (noise and ADC rounding) gets wrong."""
    theta_el = motor.p * np.asarray(plant.theta, dtype=np.float64)
    i_q_meas = measured_i_q(plant, theta_el)
    return np.asarray(motor.k_t * (i_q_meas - np.asarray(plant.i_q, dtype=np.float64)))


def angle_residual(torque_err: NDArray[np.float64], g: NDArray[np.float64], j: float,
                   dt: float) -> float:
    """Largest angle error (rad) that ``torque_err`` makes over the window once an angle and
    a speed error at its start are fitted (they are unknowns anyway)."""
    angle = np.cumsum(np.cumsum(torque_err) * dt / j) * dt
    basis = np.vstack([np.ones_like(g), g]).T
    coef, *_ = np.linalg.lstsq(basis, angle, rcond=None)
    return float(np.max(np.abs(angle - basis @ coef)))


def load_step_bounds(motor: PmsmParams, encoder_counts: int, plant: PlantLog,
                     taus: tuple[float, ...], *, history: float = 5e-3,
                     exact_torque: bool = False) -> list[FeasibleLoad]:
    """:class:`FeasibleLoad` for every step of the true load and every ``tau`` (s)."""
    t = np.asarray(plant.t, dtype=np.float64)
    theta = np.asarray(plant.theta, dtype=np.float64)
    t_load = np.asarray(plant.t_load, dtype=np.float64)
    q = 2.0 * math.pi / encoder_counts
    counts = np.floor(theta / q).astype(np.int64)  # unwrapped, on the true angle's turn
    if not np.array_equal(counts % encoder_counts, np.asarray(plant.encoder, dtype=np.int64)):
        raise ValueError("the plant's encoder counts are not floor(theta / count)")
    j, b_visc = motor.j_rotor, motor.b_visc
    decay = b_visc / j
    dt = float(t[1] - t[0])
    err = torque_error(motor, plant)
    out = []
    for k in (np.nonzero(np.diff(t_load))[0] + 1).tolist():
        t_step, step = float(t[k]), float(t_load[k] - t_load[k - 1])
        for tau in taus:
            w = (t >= t_step - history) & (t <= t_step + tau + 1e-12)
            s = np.maximum(t[w] - t_step, 0.0)  # time under the load error
            t0 = t[w] - t[w][0]
            g = (1.0 - np.exp(-decay * t0)) / decay  # angle per unit speed error
            # angle per unit load error (N*m) from the step on: J w' = -1 - B w
            h = -(s - (1.0 - np.exp(-decay * s)) / decay) / b_visc
            slack = 0.0 if exact_torque else angle_residual(err[w], g, j, dt)
            below, above = feasible_interval(theta[w], counts[w], q, g, h, slack=slack)
            out.append(FeasibleLoad(t_step=t_step, step=step, tau=tau, below=below,
                                    above=above))
    return out
