"""The motor keys, written once: ``[motor]`` (the plant's truth, every key but ``l_q``
and ``b_visc`` required) and ``[firmware.motor]`` (what the firmware believes, every key
defaulting to the truth), with the same physical ranges."""

from __future__ import annotations

import math
from typing import Any

from firmware_model.config import MotorModel
from hil.config.section import MISSING, Section
from hil.plant.params import PmsmParams

P_RANGE = (1, 100)
"""Pole pairs."""
PSI_P_RANGE = (1e-6, 10.0)
"""Permanent-magnet flux linkage, Wb."""
K_T_RANGE = (1e-5, 1e3)
"""Torque constant, N*m/A (``psi_p = k_t / (1.5 p)``)."""
L_RANGE = (1e-8, 10.0)
"""d- and q-axis inductance, H."""
R_S_RANGE = (1e-6, 1e3)
"""Stator resistance, ohm."""
J_RANGE = (1e-9, 1e3)
"""Inertia, kg*m^2."""
B_VISC_RANGE = (0.0, 1e3)
"""Viscous friction, N*m*s/rad."""


def _motor_keys(s: Section, truth: PmsmParams | None) -> dict[str, Any]:
    """The seven motor parameters of ``s``; absent keys take ``truth``'s value (required,
    if there is no truth; ``b_visc`` defaults to 0, ``l_q`` to ``l_d`` when ``l_d`` is
    given)."""
    def default(name: str) -> object:
        return MISSING if truth is None else getattr(truth, name)

    p = s.integer("p", default("p"), lo=P_RANGE[0], hi=P_RANGE[1])
    psi_p = s.number("psi_p", None, optional=True, positive=True, lo=PSI_P_RANGE[0],
                     hi=PSI_P_RANGE[1])
    k_t = s.number("k_t", None, optional=True, positive=True, lo=K_T_RANGE[0],
                   hi=K_T_RANGE[1])
    if truth is None and (psi_p is None) == (k_t is None):
        raise s.error("psi_p", "give exactly one of psi_p (Wb) and k_t (N*m/A)")
    if psi_p is not None and k_t is not None:
        raise s.error("psi_p", "give at most one of psi_p (Wb) and k_t (N*m/A)")
    if psi_p is None:
        psi_p = k_t / (1.5 * p) if k_t is not None else default("psi_p")
    l_d_given = "l_d" in s.data
    l_d = s.number("l_d", default("l_d"), positive=True, lo=L_RANGE[0], hi=L_RANGE[1])
    r_s = s.number("r_s", default("r_s"), positive=True, lo=R_S_RANGE[0], hi=R_S_RANGE[1])
    l_q = s.number("l_q", l_d if l_d_given else default("l_q"), positive=True,
                   lo=L_RANGE[0], hi=L_RANGE[1])
    j_rotor = s.number("j_rotor", default("j_rotor"), positive=True, lo=J_RANGE[0],
                       hi=J_RANGE[1])
    b_visc = s.number("b_visc", 0.0 if truth is None else truth.b_visc, lo=B_VISC_RANGE[0],
                      hi=B_VISC_RANGE[1])
    return {"r_s": r_s, "l_d": l_d, "l_q": l_q, "psi_p": psi_p, "p": p,
            "j_rotor": j_rotor, "b_visc": b_visc}


def parse_motor(s: Section) -> PmsmParams:
    """``[motor]``: the plant's motor."""
    motor = PmsmParams(**_motor_keys(s, None))
    s.done()
    return motor


def parse_firmware_motor(s: Section, truth: PmsmParams) -> tuple[MotorModel, float]:
    """``[firmware.motor]``: what the firmware believes (default: the plant's truth).

    Returns the firmware's motor model and its encoder offset, mechanical rad.
    """
    m = s.sub("motor")
    s.done()
    model = MotorModel(**_motor_keys(m, truth))
    offset_el_deg = m.number("encoder_offset_el_deg", 0.0)
    m.done()
    return model, math.radians(offset_el_deg) / model.p
