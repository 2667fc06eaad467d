"""What crosses the boundary between the power stage (plant) and the controller board.

These are the integer quantities a real drive exchanges; the CAN codec in
``hil.link`` encodes them 1:1 into the DBC's raw signal values, so an offline
run and a bus run see bit-identical inputs.

=================  =====================================================
field              meaning
=================  =====================================================
``counter``        8-bit sequence number of the measurement (0..255)
``i_a_code``       phase-a current, signed 12-bit ADC code, LSB 1/32 A
``i_b_code``       phase-b current, signed 12-bit ADC code, LSB 1/32 A
``encoder_count``  rotor position, 0..65535 counts per mechanical turn,
                   zero aligned with the d axis; wraps every revolution
``vector``         switching state 0..7 = 4*S_a + 2*S_b + S_c (1 = upper on)
``duty_*_code``    12-bit duty code 0..4095, duty = code / 4095
``enable``         False = the firmware requests the safe state (the plant
                   latches it; what the power stage then does is the
                   plant's ``[safety] safe_state``)
=================  =====================================================
"""

from __future__ import annotations

from dataclasses import dataclass

DUTY_CODE_MAX = 4095
"""Full-scale duty code: duty = code / DUTY_CODE_MAX."""


@dataclass(frozen=True, slots=True)
class Measurement:
    """One sample of the drive's sensors, as the ADC and encoder deliver it."""

    counter: int
    i_a_code: int
    i_b_code: int
    encoder_count: int


@dataclass(frozen=True, slots=True)
class GateCommand:
    """An inverter switching state chosen by FCS-MPC for one control period."""

    counter: int
    """Echo of the measurement counter this command answers."""
    vector: int
    enable: bool = True
    """False: the firmware requests the safe state (DBC ``Enable`` = 0)."""


@dataclass(frozen=True, slots=True)
class PwmCommand:
    """Three centre-aligned PWM duty cycles for one PWM period (FOC)."""

    counter: int
    """Echo of the measurement counter this command answers."""
    duty_a_code: int
    duty_b_code: int
    duty_c_code: int
    enable: bool = True
    """False: the firmware requests the safe state (DBC ``Enable`` = 0)."""


Command = GateCommand | PwmCommand


@dataclass(frozen=True, slots=True)
class FirmwareLog:
    """What the firmware believes after a step (trace columns and telemetry).

    Units: rad, rad/s, rad/s^2, N*m, A; ``cost`` is the winning value of cost (17)
    (NaN for FOC).
    """

    theta_ref: float
    omega_ref: float
    alpha_ref: float
    theta_hat: float
    omega_hat: float
    t_load_hat: float
    i_d_hat: float
    i_q_hat: float
    cost: float
