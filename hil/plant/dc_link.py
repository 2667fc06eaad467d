"""The DC-link model: a capacitor between the supply and the inverter (``[dc_link]``).

Physics, over one control period of length ``dt`` with the inverter's mean DC current
``i_dc`` (A, positive when the inverter draws from the link; negative in regeneration)::

    C du/dt = g_s (u_s - u) - i_dc - g_ch u

``g_s = 1 / r_source`` while the supply conducts (always, or with ``rectifier`` only while
u < u_s: a diode front end cannot take energy back), ``g_ch = 1 / r_chopper`` while the
brake chopper conducts (decided at the period's start: u >= u_chopper). With constant
conductances the solution is exact: ``u(t) = u_inf + (u0 - u_inf) exp(-t g / C)``,
``u_inf = (g_s u_s - i_dc) / g``, ``g = g_s + g_ch`` (``g = 0``: ``u0 - i_dc t / C``). A
rectifier whose supply starts or stops conducting inside the period (u crossing u_s) is
split there exactly. The link never goes below 0 V (the inverter's diodes clamp it).

:func:`dc_current` of the emulator gives ``i_dc`` from the legs' states and the phase
currents at the period's two ends (trapezoid): a leg whose upper switch is on carries its
phase current from the link, a leg with its switches off carries it through its upper
diode only while it flows out of the motor (charging the link), a lower switch or an open
leg nothing; a PWM leg its duty times its current.

Examples
--------
>>> import math
>>> u, chop = dc_link_update(48.0, -10.0, 1e-3, 48.0, 1e-3, 0.5, 0, math.inf, math.inf)
>>> round(u, 6) == round(48.0 + 5.0 * (1.0 - math.exp(-2.0)), 6), chop
(True, 0)
"""

from __future__ import annotations

import math

from firmware_model.jit import kernel


@kernel
def dc_link_update(  # noqa: PLR0917  (positional kernel)
    u0: float, i_dc: float, dt: float, u_s: float, c: float, r_s: float, rectifier: int,
    u_chopper: float, r_chopper: float,
) -> tuple[float, int]:
    """The link voltage (V) ``dt`` seconds after ``u0`` under the mean DC current ``i_dc``,
    and whether the chopper conducted (1/0)."""
    chop = 1 if u0 >= u_chopper else 0
    g_ch = 1.0 / r_chopper if chop == 1 else 0.0
    g_s = 1.0 / r_s
    u = u0
    left = dt
    for _ in range(3):  # a rectifier's supply starts or stops conducting at most once or twice
        if left <= 0.0:
            break
        # at u = u_s a rectifier conducts when the link would fall without it
        source = rectifier == 0 or u < u_s or (u == u_s and g_ch * u + i_dc > 0.0)
        g = g_s + g_ch if source else g_ch
        j = g_s * u_s - i_dc if source else -i_dc
        t_cross = math.inf
        if g > 0.0:
            u_inf = j / g
            tau = c / g
            if rectifier != 0 and ((source and u < u_s < u_inf)
                                   or (not source and u_inf < u_s < u)):
                t_cross = tau * math.log((u_inf - u) / (u_inf - u_s))
            if t_cross >= left:
                u = u_inf + (u - u_inf) * math.exp(-left / tau)
                left = 0.0
            else:
                u = u_s
                left -= t_cross
        else:
            slope = j / c
            if rectifier != 0 and slope < 0.0 and u > u_s:
                t_cross = (u - u_s) / -slope
            if t_cross >= left:
                u += slope * left
                left = 0.0
            else:
                u = u_s
                left -= t_cross
    return max(u, 0.0), chop
