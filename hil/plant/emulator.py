"""The power stage as the firmware sees it: measurements out, gate commands in.

:class:`PlantEmulator` is shared by the offline simulation and the plant process
on the bus, so both advance the physics identically (the basis of the lockstep
bench reproducing its offline twin bit for bit).

Timing (SPEC §3): measurement k is sampled at t_k = k * control_period. With
``actuation_delay_steps = 0`` the command answering measurement k acts over
[t_k, t_{k+1}]; with 1 it acts over [t_{k+1}, t_{k+2}] (vector 0 / 50 % duties
before the first command).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from firmware_model.signals import DUTY_CODE_MAX, GateCommand, PwmCommand
from hil.plant.inverter import SQRT3, commutations, pwm_segments, vector_voltage
from hil.plant.pmsm import PmsmPlant
from hil.plant.sensors import Sensors

if TYPE_CHECKING:
    import numpy as np

    from firmware_model.signals import Command, Measurement
    from hil.plant.params import InverterParams, LoadProfile, PmsmParams, SensorParams


@dataclass(slots=True)
class PlantLog:
    """Per control step rows (state at t_k, measurement k, command applied over step k)."""

    t: list[float] = field(default_factory=list)
    theta: list[float] = field(default_factory=list)
    omega: list[float] = field(default_factory=list)
    i_d: list[float] = field(default_factory=list)
    i_q: list[float] = field(default_factory=list)
    t_load: list[float] = field(default_factory=list)
    i_a_meas: list[float] = field(default_factory=list)
    i_b_meas: list[float] = field(default_factory=list)
    encoder: list[int] = field(default_factory=list)
    vector: list[int] = field(default_factory=list)
    duty_a: list[float] = field(default_factory=list)
    duty_b: list[float] = field(default_factory=list)
    duty_c: list[float] = field(default_factory=list)
    leg_transitions: int = 0


class PlantEmulator:
    """PMSM + inverter + sensors + load, stepped one control period per command.

    Parameters
    ----------
    motor, inverter, sensors, load
        Physical parameters.
    control_period : float
        Period of one step (s): T_s for FCS-MPC, the PWM period for FOC.
    pwm : bool
        True when the commands are PWM duty codes (FOC), False for gate vectors.
    actuation_delay_steps : int
        0 or 1, see the module docstring.
    rng : numpy.random.Generator
        Source of sensor noise (seeded by the scenario).
    sample_dt : float
        Grid of the true-state samples used by the metrics (s).
    """

    def __init__(
        self,
        motor: PmsmParams,
        inverter: InverterParams,
        sensors: SensorParams,
        load: LoadProfile,
        *,
        control_period: float,
        pwm: bool,
        actuation_delay_steps: int,
        rng: np.random.Generator,
        sample_dt: float = 5e-6,
    ) -> None:
        if not control_period > 0.0:
            raise ValueError(f"control_period must be > 0, got {control_period!r}")
        if actuation_delay_steps not in (0, 1):
            raise ValueError("actuation_delay_steps must be 0 or 1")
        self.motor = motor
        self.inverter = inverter
        self.control_period = control_period
        self.pwm = pwm
        self.delay = actuation_delay_steps
        self.plant = PmsmPlant(motor, load, sample_dt=sample_dt)
        self.sensors = Sensors(sensors, rng)
        self._lsb = sensors.adc_lsb
        self.log = PlantLog()
        self._k = 0
        self._pending: Command = self._idle_command()
        self._legs = 0
        self._last: Measurement | None = None

    def _idle_command(self) -> Command:
        if self.pwm:
            half = (DUTY_CODE_MAX + 1) // 2
            return PwmCommand(counter=0, duty_a_code=half, duty_b_code=half, duty_c_code=half)
        return GateCommand(counter=0, vector=0)

    @property
    def steps(self) -> int:
        """Control periods simulated so far."""
        return self._k

    def _measure(self) -> Measurement:
        p = self.plant
        th_el = self.motor.p * p._theta
        c, s = math.cos(th_el), math.sin(th_el)
        i_alpha = p._i_d * c - p._i_q * s
        i_beta = p._i_d * s + p._i_q * c
        i_b = -0.5 * i_alpha + 0.5 * SQRT3 * i_beta
        meas = self.sensors.measure(self._k, i_alpha, i_b, p._theta)
        self._last = meas
        return meas

    def start(self) -> Measurement:
        """Reset to standstill at t = 0 and return measurement 0."""
        self.plant.reset()
        self.log = PlantLog()
        self._k = 0
        self._pending = self._idle_command()
        self._legs = 0
        return self._measure()

    def step(self, command: Command) -> Measurement:
        """Take the command answering the latest measurement, advance one period.

        Returns the measurement at the end of the period.
        """
        if self._last is None:
            raise RuntimeError("call start() before step()")
        if self.pwm != isinstance(command, PwmCommand):
            kind = "PwmCommand" if self.pwm else "GateCommand"
            raise TypeError(f"this plant takes {kind}, got {type(command).__name__}")
        if self.delay == 0:
            applied = command
        else:
            applied, self._pending = self._pending, command
        self._log_row(applied)
        t0 = self._k * self.control_period
        t1 = (self._k + 1) * self.control_period
        u_dc = self.inverter.u_dc
        plant = self.plant
        if isinstance(applied, GateCommand):
            self.log.leg_transitions += commutations(self._legs, applied.vector)
            self._legs = applied.vector
            u_alpha, u_beta = vector_voltage(applied.vector, u_dc)
            plant.advance(u_alpha, u_beta, t1)
        else:
            t = t0
            segments = pwm_segments(
                applied.duty_a_code / DUTY_CODE_MAX,
                applied.duty_b_code / DUTY_CODE_MAX,
                applied.duty_c_code / DUTY_CODE_MAX,
                self.control_period,
            )
            for i, (duration, vector) in enumerate(segments):
                self.log.leg_transitions += commutations(self._legs, vector)
                self._legs = vector
                t = t1 if i == len(segments) - 1 else t + duration
                u_alpha, u_beta = vector_voltage(vector, u_dc)
                plant.advance(u_alpha, u_beta, t)
        self._k += 1
        return self._measure()

    def _log_row(self, applied: Command) -> None:
        log, p, meas = self.log, self.plant, self._last
        assert meas is not None
        log.t.append(p._t)
        log.theta.append(p._theta)
        log.omega.append(p._omega)
        log.i_d.append(p._i_d)
        log.i_q.append(p._i_q)
        log.t_load.append(p.load.at(p._t))
        log.i_a_meas.append(meas.i_a_code * self._lsb)
        log.i_b_meas.append(meas.i_b_code * self._lsb)
        log.encoder.append(meas.encoder_count)
        if isinstance(applied, GateCommand):
            log.vector.append(applied.vector)
            nan = math.nan
            log.duty_a.append(nan)
            log.duty_b.append(nan)
            log.duty_c.append(nan)
        else:
            log.vector.append(-1)
            log.duty_a.append(applied.duty_a_code / DUTY_CODE_MAX)
            log.duty_b.append(applied.duty_b_code / DUTY_CODE_MAX)
            log.duty_c.append(applied.duty_c_code / DUTY_CODE_MAX)
