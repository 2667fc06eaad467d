"""PMSM dq model integrated under a piecewise-constant alpha-beta inverter voltage.

The inverter holds its alpha-beta voltage over each interval, so the dq voltage
rotates with the rotor inside the interval (unlike gym-electric-motor, which
freezes u_dq per step). The model (SPEC §1, physical signs)::

    L_d di_d/dt = u_d - r_s i_d + p omega L_q i_q
    L_q di_q/dt = u_q - r_s i_q - p omega L_d i_d - p omega psi_p
    J   domega/dt = 1.5 p (psi_p i_q + (L_d - L_q) i_d i_q) - b_visc omega - t_load
        dtheta/dt = omega

is integrated with classic RK4 on sub-steps of at most ``h_max`` (default 5 µs; within
1e-6 A of a 0.1 µs RK4 over 20 ms at 200 rad/s, tests/plant),,
which stop exactly at every sample instant, every load-torque change and every
inverter switching instant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from hil.plant.params import LoadProfile, PmsmParams

_EPS_T = 1e-12
"""Two instants closer than this (s) are the same instant."""


@dataclass(frozen=True, slots=True)
class PlantState:
    """True plant state: t (s), i_d, i_q (A), omega (rad/s, mech), theta (rad, mech,
    multi-turn), t_load (N*m)."""

    t: float
    i_d: float
    i_q: float
    omega: float
    theta: float
    t_load: float


class SampleLog:
    """True states sampled on a fixed grid (every ``sample_dt``)."""

    __slots__ = ("i_d", "i_q", "omega", "t", "t_load", "theta")

    def __init__(self) -> None:
        self.t: list[float] = []
        self.i_d: list[float] = []
        self.i_q: list[float] = []
        self.omega: list[float] = []
        self.theta: list[float] = []
        self.t_load: list[float] = []


class PmsmPlant:
    """The motor and its mechanical load, advanced under constant alpha-beta voltages.

    Parameters
    ----------
    motor : PmsmParams
        Machine parameters.
    load : LoadProfile
        Load torque as a function of time.
    sample_dt : float
        Grid (s) on which true states are recorded into :attr:`samples`.
    h_max : float
        Largest RK4 sub-step (s).

    Examples
    --------
    >>> from hil.plant.params import LoadProfile, PmsmParams
    >>> m = PmsmParams(r_s=0.12, l_d=3.3e-4, l_q=3.3e-4, psi_p=0.07 / 7.5, p=5, j_rotor=5.88e-4)
    >>> plant = PmsmPlant(m, LoadProfile())
    >>> plant.advance(1.0, 0.0, 1e-3)
    >>> plant.state.i_d > 0
    True
    """

    def __init__(
        self,
        motor: PmsmParams,
        load: LoadProfile,
        *,
        sample_dt: float = 5e-6,
        h_max: float = 5e-6,
    ) -> None:
        if not sample_dt > 0.0 or not h_max > 0.0:
            raise ValueError("sample_dt and h_max must be > 0")
        self.motor = motor
        self.load = load
        self.sample_dt = sample_dt
        self.h_max = h_max
        self._load_changes = load.change_times()
        self.samples = SampleLog()
        self.reset()

    def reset(self, i_d: float = 0.0, i_q: float = 0.0, omega: float = 0.0,
              theta: float = 0.0) -> None:
        """Restart at t = 0 from the given state and clear the samples."""
        self._t = 0.0
        self._i_d = i_d
        self._i_q = i_q
        self._omega = omega
        self._theta = theta
        self.samples = SampleLog()
        self._next_sample = 0
        self._record()

    @property
    def t(self) -> float:
        """Current simulated time (s)."""
        return self._t

    @property
    def state(self) -> PlantState:
        """The current true state."""
        return PlantState(self._t, self._i_d, self._i_q, self._omega, self._theta,
                          self.load.at(self._t))

    def _record(self) -> None:
        s = self.samples
        s.t.append(self._t)
        s.i_d.append(self._i_d)
        s.i_q.append(self._i_q)
        s.omega.append(self._omega)
        s.theta.append(self._theta)
        s.t_load.append(self.load.at(self._t))
        self._next_sample += 1

    def _next_load_change(self, t: float) -> float:
        for change in self._load_changes:
            if change > t + _EPS_T:
                return change
        return math.inf

    def advance(self, u_alpha: float, u_beta: float, t_end: float) -> None:
        """Integrate from the current time to ``t_end`` (s) under constant u_alpha, u_beta (V)."""
        m = self.motor
        r_s, l_d, l_q, psi, p, j, b = m.r_s, m.l_d, m.l_q, m.psi_p, m.p, m.j_rotor, m.b_visc
        kt15 = 1.5 * p
        dl = l_d - l_q
        inv_ld, inv_lq, inv_j = 1.0 / l_d, 1.0 / l_q, 1.0 / j
        t = self._t
        i_d, i_q, w, th = self._i_d, self._i_q, self._omega, self._theta
        next_sample_t = self._next_sample * self.sample_dt
        next_change = self._next_load_change(t)
        t_load = self.load.at(t)
        cos, sin = math.cos, math.sin

        def deriv(i_d: float, i_q: float, w: float, th: float) -> tuple[float, float, float]:
            c = cos(p * th)
            s = sin(p * th)
            u_d = u_alpha * c + u_beta * s
            u_q = -u_alpha * s + u_beta * c
            pw = p * w
            did = (u_d - r_s * i_d + pw * l_q * i_q) * inv_ld
            diq = (u_q - r_s * i_q - pw * (l_d * i_d + psi)) * inv_lq
            dw = (kt15 * (psi * i_q + dl * i_d * i_q) - b * w - t_load) * inv_j
            return did, diq, dw

        while t < t_end - _EPS_T:
            t_next = min(t_end, next_sample_t, next_change, t + self.h_max)
            h = t_next - t
            a1, b1, c1 = deriv(i_d, i_q, w, th)
            h2 = 0.5 * h
            a2, b2, c2 = deriv(i_d + h2 * a1, i_q + h2 * b1, w + h2 * c1, th + h2 * w)
            w2 = w + h2 * c1
            a3, b3, c3 = deriv(i_d + h2 * a2, i_q + h2 * b2, w + h2 * c2, th + h2 * w2)
            w3 = w + h2 * c2
            a4, b4, c4 = deriv(i_d + h * a3, i_q + h * b3, w + h * c3, th + h * w3)
            w4 = w + h * c3
            h6 = h / 6.0
            i_d += h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            i_q += h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
            th += h6 * (w + 2.0 * w2 + 2.0 * w3 + w4)
            w += h6 * (c1 + 2.0 * c2 + 2.0 * c3 + c4)
            t = t_next
            if abs(t - next_sample_t) <= _EPS_T:
                t = next_sample_t
                self._t, self._i_d, self._i_q, self._omega, self._theta = t, i_d, i_q, w, th
                self._record()
                next_sample_t = self._next_sample * self.sample_dt
            if abs(t - next_change) <= _EPS_T:
                t = next_change
                next_change = self._next_load_change(t)
                t_load = self.load.at(t)
        if abs(t - t_end) <= _EPS_T:
            t = t_end
        self._t, self._i_d, self._i_q, self._omega, self._theta = t, i_d, i_q, w, th
