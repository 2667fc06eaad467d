"""Amplitude limits of a stimulus, checked before it runs.

A rigid-body estimate of the q current each sine component needs, at its angular
frequency ``w`` with amplitude ``A`` (the plant's ``J``, ``k_t``):

=============  =====================  =========================================
point          current estimate       why
=============  =====================  =========================================
``theta_ref``  ``J w^2 A / k_t``      accelerate the inertia along ``A sin wt``
``omega_ref``  ``J w A / k_t``        the same for a speed amplitude
``i_q_ref``    ``A``                  the current itself
``t_load``     ``A / k_t``            the torque that holds the load
``u_q``        ``A / |R + j w L_q|``  the current the winding lets through
=============  =====================  =========================================

summed over components that act together (a multisine: a bound on its peak), the
largest of components that follow each other (a stepped sine), plus the friction and
the ramp's acceleration ``J offset / ramp`` of an ``omega_ref`` offset. The voltage
estimate is ``|R + j w L_q|`` times each component's current plus the back-EMF
``p psi_p`` of its speed amplitude (summed or the largest, likewise) and of the offset;
at ``u_q`` that is the amplitude itself. Either above its limit (``i_max``,
``u_dc / sqrt 3``) refuses the stimulus, naming the limit and the largest amplitude
allowed (the estimates scale with the amplitude).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from hil.stimuli.stimulus import UNITS, offset_ramp_s

if TYPE_CHECKING:
    from hil.config import BenchConfig
    from hil.stimuli.stimulus import Plan


@dataclass(frozen=True, slots=True)
class Estimate:
    """Rigid-body peak estimates of a stimulus: current (A) and voltage (V), each split
    into the part that scales with the amplitude and the operating point's."""

    current_a: float
    current_offset_a: float
    voltage_v: float
    voltage_offset_v: float


def estimate(config: BenchConfig, plan: Plan) -> Estimate:
    """The rigid-body current and voltage estimates of ``plan`` on ``config``'s motor."""
    m = config.motor
    k_t = m.k_t
    stim = plan.stimulus
    parts = [_component(config, stim.point, f, amp) for f, amp in plan.component_amplitudes]
    if plan.simultaneous:
        current = sum(p[0] for p in parts)
        voltage = sum(p[1] for p in parts)
        speed = sum(p[2] for p in parts)
    else:  # one after the other: the worst one
        current = max((p[0] for p in parts), default=0.0)
        voltage = max((p[1] + emf_of(config) * p[2] for p in parts), default=0.0)
        speed = 0.0
    offset_speed = abs(stim.offset) if stim.point == "omega_ref" else 0.0
    ramp = offset_ramp_s(stim)
    i_off = (m.b_visc * offset_speed
             + (m.j_rotor * offset_speed / ramp if ramp > 0.0 else 0.0)) / k_t
    emf = emf_of(config)
    return Estimate(current, i_off, voltage + emf * speed, emf * offset_speed + m.r_s * i_off)


def emf_of(config: BenchConfig) -> float:
    """Back-EMF per rad/s of the plant's motor, V*s/rad (``p psi_p``)."""
    return config.motor.p * config.motor.psi_p


def _component(config: BenchConfig, point: str, f: float, amp: float
               ) -> tuple[float, float, float]:
    """``(current A, voltage V without back-EMF, speed amplitude rad/s)`` of one sine."""
    m = config.motor
    k_t = m.k_t
    w = 2.0 * math.pi * f
    a = abs(amp)
    z = math.hypot(m.r_s, w * m.l_q)
    if point == "theta_ref":
        i, s = m.j_rotor * w * w * a / k_t, w * a
    elif point == "omega_ref":
        i, s = m.j_rotor * w * a / k_t, a
    elif point == "i_q_ref":
        i, s = a, k_t * a / (m.j_rotor * w)
    elif point == "t_load":
        i, s = a / k_t, a / (m.j_rotor * w)
    else:  # u_q: the amplitude itself drives the winding
        i = a / z
        s = k_t * i / (m.j_rotor * w)
    return i, z * i, s


def check(config: BenchConfig, plan: Plan) -> str | None:
    """Why ``plan`` may not run on ``config`` (the limit and the largest amplitude
    allowed), or None when it fits."""
    est = estimate(config, plan)
    stim = plan.stimulus
    unit = UNITS[stim.point]
    i_max = config.firmware.i_max
    u_lim = config.inverter.u_dc / math.sqrt(3.0)
    amp = abs(stim.amplitude)
    scales: list[tuple[float, str]] = []
    if est.current_a + est.current_offset_a > i_max:
        room = max(0.0, i_max - est.current_offset_a)
        scales.append((room / est.current_a if est.current_a > 0 else 0.0,
                       f"its rigid-body current estimate "
                       f"{est.current_a + est.current_offset_a:.3g} A "
                       f"exceeds i_max = {i_max:g} A"))
    if est.voltage_v + est.voltage_offset_v > u_lim:
        room = max(0.0, u_lim - est.voltage_offset_v)
        scales.append((room / est.voltage_v if est.voltage_v > 0 else 0.0,
                       f"its voltage estimate {est.voltage_v + est.voltage_offset_v:.3g} V "
                       f"exceeds the voltage limit u_dc/sqrt(3) = {u_lim:.3g} V"))
    if not scales:
        return None
    scale = min(sc for sc, _ in scales)
    why = " and ".join(w for _, w in scales)
    return (f"stimulus {stim.signal} at {stim.point}, amplitude {amp:g} {unit}: {why}; the "
            f"largest amplitude allowed is {amp * scale:.4g} {unit}")
