"""Can the drive follow the working cycle at all? Peak current and voltage it needs.

Along the reference (the ramp generator's exact ``theta, omega, alpha``) and the load
profile, the plant's true motor needs

* the current ``i_q = (J alpha + B omega + T_l) / k_t`` (A), against the firmware's
  ``i_max`` (and the ADC's full scale);
* the steady-state voltage ``u_d = -p omega L_q i_q``, ``u_q = R i_q + p omega psi_p``
  (``i_d = 0``), ``|u_dq|`` against the inverter's linear range ``U_dc / sqrt(3)``.

Steps of ``alpha`` and of the load ask for a current step, which the current loop
takes within a few periods (its ``L di/dt`` is a transient, not a steady demand): the
check evaluates just before and just after every step. A cycle that needs more than
the limits cannot be followed by any controller; ``hil check`` refuses it (exit 1),
``hil simulate`` and ``hil bench`` warn.

Examples
--------
>>> from pathlib import Path
>>> import hil
>>> from hil.config import BenchConfig
>>> root = Path(hil.__file__).resolve().parents[1]
>>> cfg = BenchConfig.from_toml(root / "bench_configs" / "paper_mpc_position_designed.toml")
>>> f = cycle_feasibility(cfg)
>>> round(f.current_peak, 1), round(f.voltage_peak, 1), f.feasible
(38.1, 18.7, True)
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from firmware_model.ramp import RampGenerator

if TYPE_CHECKING:
    from hil.config import BenchConfig

logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True, kw_only=True)
class Feasibility:
    """What the cycle needs against what the drive has.

    ==================  =====  ==================================================
    ``current_peak``    A      largest ``|i_q|`` the cycle needs
    ``current_at``      s      when
    ``current_limit``   A      the firmware's ``i_max``
    ``adc_full_scale``  A      largest current the ADC codes (+-)
    ``voltage_peak``    V      largest steady-state ``|u_dq|`` the cycle needs
    ``voltage_at``      s      when
    ``voltage_limit``   V      ``U_dc / sqrt(3)``, the SVPWM linear range
    ``problems``        -      one sentence per violated limit, with the numbers
    ==================  =====  ==================================================
    """

    current_peak: float
    current_at: float
    current_limit: float
    adc_full_scale: float
    voltage_peak: float
    voltage_at: float
    voltage_limit: float
    problems: tuple[str, ...]

    @property
    def feasible(self) -> bool:
        """No limit is exceeded."""
        return not self.problems

    def describe(self) -> list[str]:
        """Report lines (the numbers and the verdict)."""
        lines = [
            f"cycle needs |i_q| up to {self.current_peak:.1f} A at t = {self.current_at:.4f} s "
            f"(i_max {self.current_limit:.1f} A, "
            f"{100 * self.current_peak / self.current_limit:.0f} %)",
            f"cycle needs |u_dq| up to {self.voltage_peak:.1f} V at t = {self.voltage_at:.4f} s "
            f"(linear range U_dc/sqrt(3) = {self.voltage_limit:.1f} V, "
            f"{100 * self.voltage_peak / self.voltage_limit:.0f} %)",
        ]
        lines.extend(f"INFEASIBLE: {p}" for p in self.problems)
        if self.feasible:
            lines.append("feasible: the cycle fits the current limit and the DC link")
        return lines


def _instants(config: BenchConfig) -> np.ndarray:
    """0.1 ms grid plus both sides of every ramp corner and load step."""
    end = config.scenario.duration
    grid = np.arange(0.0, end, 1e-4)
    corners = [seg[0] for seg in RampGenerator(config.firmware.moves).segments]
    corners += list(config.scenario.load.change_times())
    eps = 1e-9
    extra = [c + d for c in corners for d in (-eps, eps) if 0.0 <= c + d <= end]
    return np.unique(np.concatenate((grid, np.asarray(extra, dtype=np.float64), [end])))


def _load_at(config: BenchConfig, t: np.ndarray) -> np.ndarray:
    load = np.full(t.shape, config.scenario.load.t_load_initial)
    for start, torque, slope in config.scenario.load.breakpoints():  # steps and ramps
        after = t >= start
        load[after] = torque + slope * (t[after] - start)
    return load


def cycle_feasibility(config: BenchConfig) -> Feasibility:
    """Peak current and voltage the cycle of ``config`` needs (the plant's true motor)."""
    t = _instants(config)
    ramp = RampGenerator(config.firmware.moves)
    alpha = np.asarray([ramp.reference(float(x))[2] for x in t.tolist()])
    _theta, omega = ramp.references(t)
    m = config.motor
    i_q = (m.j_rotor * alpha + m.b_visc * omega + _load_at(config, t)) / m.k_t
    w_el = m.p * omega
    u_d = -w_el * m.l_q * i_q
    u_q = m.r_s * i_q + w_el * m.psi_p
    u = np.hypot(u_d, u_q)
    ki = int(np.argmax(np.abs(i_q)))
    ku = int(np.argmax(u))
    i_peak = float(abs(i_q[ki]))
    u_peak = float(u[ku])
    i_max = config.firmware.i_max
    full_scale = -config.sensors.adc_code_min * config.sensors.adc_lsb
    u_lim = config.inverter.u_dc / math.sqrt(3.0)
    problems = []
    if i_peak > i_max:
        problems.append(
            f"the cycle needs {i_peak:.1f} A at t = {t[ki]:.4f} s ((J alpha + B omega + T_l)"
            f" / k_t), above i_max = {i_max:.1f} A")
    if i_max > full_scale:
        problems.append(f"i_max = {i_max:.1f} A is beyond the ADC's +-{full_scale:.1f} A")
    if u_peak > u_lim:
        problems.append(
            f"the cycle needs |u_dq| = {u_peak:.1f} V at t = {t[ku]:.4f} s (back-EMF + R i + "
            f"p omega L i), above U_dc/sqrt(3) = {u_lim:.1f} V (U_dc = "
            f"{config.inverter.u_dc:.1f} V)")
    return Feasibility(current_peak=i_peak, current_at=float(t[ki]), current_limit=i_max,
                       adc_full_scale=full_scale, voltage_peak=u_peak,
                       voltage_at=float(t[ku]), voltage_limit=u_lim, problems=tuple(problems))


def warn_if_infeasible(config: BenchConfig) -> Feasibility:
    """Log a warning naming each violated limit (``hil simulate`` / ``hil bench``)."""
    feasibility = cycle_feasibility(config)
    for problem in feasibility.problems:
        logger.warning("infeasible cycle (%s): %s; the run goes on", config.name, problem)
    return feasibility
