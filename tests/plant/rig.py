"""The plant tests' rig: the test motor and a plant emulator with ideal switching (no PWM,
no actuation delay), so each test's expected values follow from the circuit alone."""

from __future__ import annotations

import numpy as np

from hil.plant.emulator import PlantEmulator
from hil.plant.faults import FaultWindow, PlantFaultSchedule
from hil.plant.params import (
    DcLinkParams,
    InverterParams,
    LoadProfile,
    PmsmParams,
    SafetyParams,
    SensorParams,
)

MOTOR = PmsmParams(r_s=0.12, l_d=0.33e-3, l_q=0.33e-3, psi_p=0.07 / 7.5, p=5,
                   j_rotor=5.88e-4, b_visc=1e-4)
"""The test motor (the paper's 7.5 V/krpm servo: L/R = 2.75 ms)."""
T_S = 25e-6
"""Control period (s)."""


def ideal_emulator(*, motor: PmsmParams = MOTOR, u_dc: float = 48.0,
                   load: LoadProfile | None = None, noise: float = 0.0, seed: int = 1,
                   safety: SafetyParams | None = None, faults: tuple[FaultWindow, ...] = (),
                   dc_link: DcLinkParams | None = None) -> PlantEmulator:
    """A :class:`PlantEmulator` of ``motor`` at ``u_dc`` (V), switching ideally every
    ``T_S`` with no actuation delay; current-sensor noise ``noise`` (A, std), its RNG
    seeded with ``seed``. Not started."""
    return PlantEmulator(motor, InverterParams(u_dc=u_dc), SensorParams(current_noise_std=noise),
                         load or LoadProfile(), control_period=T_S, pwm=False,
                         actuation_delay_steps=0, rng=np.random.default_rng(seed),
                         safety=safety, faults=PlantFaultSchedule(faults), dc_link=dc_link)
