"""A scenario's stimuli in the firmware's and the plant's terms.

Firmware points (``theta_ref``, ``omega_ref``, ``i_q_ref``, ``u_q``) become component rows
of :class:`~firmware_model.config.FirmwareConfig` (``stimuli``); ``t_load`` joins the
plant's load profile as a table (a point every control period, linear between).
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

from firmware_model.config import ControllerKind
from hil.plant.params import table_profile
from hil.stimuli.stimulus import load_table, plan

if TYPE_CHECKING:
    from firmware_model.config import FirmwareConfig
    from hil.plant.params import LoadProfile
    from hil.stimuli.stimulus import Stimulus

CURRENT_LOOP_POINTS = ("i_q_ref", "u_q")
"""Points only a controller with a current loop and a modulator has (FOC)."""


def apply_stimuli(firmware: FirmwareConfig, load: LoadProfile,
                  stimuli: tuple[Stimulus, ...]) -> tuple[FirmwareConfig, LoadProfile]:
    """``firmware`` and ``load`` with ``stimuli`` added (unchanged for none).

    Raises
    ------
    ValueError
        A current-loop point on an MPC controller, or a stimulus that does not fit the
        control period.
    """
    if not stimuli:
        return firmware, load
    dt = firmware.control_period
    rows: list[tuple[float, ...]] = []
    for stim in stimuli:
        if stim.point in CURRENT_LOOP_POINTS and firmware.kind is not ControllerKind.FOC:
            raise ValueError(f"point {stim.point} needs a current loop: controller "
                             f"{firmware.kind.value} has none (FOC has; use theta_ref, "
                             "omega_ref or t_load)")
        p = plan(stim, dt)
        if stim.point == "t_load":
            table = load_table(p.rows, dt, p.end_s, load)
            load = table_profile(load.t_load_initial, table)
        else:
            rows += p.rows
    return replace(firmware, stimuli=tuple(rows)), load
