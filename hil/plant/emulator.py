"""The power stage as the firmware sees it: measurements out, gate commands in.

:class:`PlantEmulator` is shared by the offline simulation and the plant process
on the bus, so both advance the physics identically (the basis of the lockstep
bench reproducing its offline twin bit for bit).

Timing (docs/design/spec.md §3): measurement k is sampled at t_k = k * control_period. With
``actuation_delay_steps = 0`` the command answering measurement k acts over
[t_k, t_{k+1}]; with 1 it acts over [t_{k+1}, t_{k+2}] (vector 0 / 50 % duties
before the first command).

The compiled kernels of one period are in :mod:`hil.plant.step`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from firmware_model.jit import JIT, float_buffer, grown
from firmware_model.signals import DUTY_CODE_MAX, GateCommand, Measurement, PwmCommand
from hil.plant import layout as lay
from hil.plant.circuit import TOPO_THREE, phase_currents
from hil.plant.faults import FaultRunner, PlantFaultSchedule
from hil.plant.motor import PmsmPlant
from hil.plant.params import Integrator, LatchCause, SafeState, SafetyParams
from hil.plant.pmsm import latch, table_columns
from hil.plant.step import DISABLE, ENABLED, SAFE_TICK, emulator_step, measure

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from firmware_model.jit import FloatBuffer, IntBuffer
    from firmware_model.signals import Command
    from hil.plant.params import (
        DcLinkParams,
        InverterParams,
        LoadProfile,
        PmsmParams,
        SensorParams,
    )

__all__ = ["DISABLE", "ENABLED", "NOISE_BLOCK", "SAFE_TICK", "PlantBuffers", "PlantEmulator",
           "PlantLog", "emulator_step"]

NOISE_BLOCK = 8192
"""Sensor noise is drawn in blocks of this many values (reproducible from the seed)."""
_RESERVE_STEPS = 2048


@dataclass(slots=True)
class PlantLog:
    """Per control step rows (state at t_k, measurement k, command applied over step k).

    Columns are lists or arrays (a plant emulator hands out read-only array views).
    """

    t: list[float] | NDArray[np.float64] = field(default_factory=list)
    theta: list[float] | NDArray[np.float64] = field(default_factory=list)
    omega: list[float] | NDArray[np.float64] = field(default_factory=list)
    i_d: list[float] | NDArray[np.float64] = field(default_factory=list)
    i_q: list[float] | NDArray[np.float64] = field(default_factory=list)
    t_load: list[float] | NDArray[np.float64] = field(default_factory=list)
    i_a_meas: list[float] | NDArray[np.float64] = field(default_factory=list)
    i_b_meas: list[float] | NDArray[np.float64] = field(default_factory=list)
    encoder: list[int] | NDArray[np.int64] = field(default_factory=list)
    vector: list[int] | NDArray[np.int64] = field(default_factory=list)
    duty_a: list[float] | NDArray[np.float64] = field(default_factory=list)
    duty_b: list[float] | NDArray[np.float64] = field(default_factory=list)
    duty_c: list[float] | NDArray[np.float64] = field(default_factory=list)
    latch: list[int] | NDArray[np.int64] = field(default_factory=list)
    """Latched protection at t_k (:class:`~hil.plant.params.LatchCause` bits; 0 = none)."""
    i_a: list[float] | NDArray[np.float64] = field(default_factory=list)
    """True phase currents at t_k, A (exactly 0 in an open phase)."""
    i_b: list[float] | NDArray[np.float64] = field(default_factory=list)
    i_c: list[float] | NDArray[np.float64] = field(default_factory=list)
    u_dc: list[float] | NDArray[np.float64] = field(default_factory=list)
    """DC-link voltage at t_k, V."""
    leg_transitions: int = 0


class PlantBuffers(NamedTuple):
    """The flat buffers :func:`emulator_step` works on (see :mod:`hil.plant.layout`)."""

    f: FloatBuffer
    n: IntBuffer
    samples: FloatBuffer
    rows: FloatBuffer


class PlantEmulator:
    """PMSM + inverter + sensors + load, stepped one control period per command.

    One step is one call of the kernel :func:`emulator_step` (compiled when numba is
    available) over the flat buffers of :mod:`hil.plant.layout`; the offline loop
    runs the same kernel, so both advance the physics bit for bit alike.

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
        Source of sensor noise (seeded by the scenario), drawn in blocks of
        :data:`NOISE_BLOCK`.
    sample_dt : float
        Grid of the true-state samples used by the metrics (s).
    safety : SafetyParams, optional
        Safe state and hardware trips (default: active short circuit, no trips).
    faults : PlantFaultSchedule, optional
        Physical faults over the run (:mod:`hil.plant.faults`).
    dc_link : DcLinkParams, optional
        The DC-link model (:mod:`hil.plant.dc_link`); None (default): an ideal source of
        ``inverter.u_dc``. With it ``dc_link_sag`` lowers the supply behind the link.
    integrator : Integrator
        The interval solution where it applies (default) or RK4 everywhere
        (:mod:`hil.plant.interval`); :attr:`intervals` counts which advanced each interval.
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
        safety: SafetyParams | None = None,
        faults: PlantFaultSchedule | None = None,
        dc_link: DcLinkParams | None = None,
        integrator: Integrator = Integrator.CLOSED_FORM,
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
        self.plant = PmsmPlant(motor, load, sample_dt=sample_dt, integrator=integrator)
        self.sensor_params = sensors
        self._rng = rng
        self._lsb = sensors.adc_lsb
        self._sigma = sensors.current_noise_std
        self._samples_per_step = int(control_period / sample_dt) + 2
        f, n = self.plant.f, self.plant.n
        f[lay.U_DC] = inverter.u_dc
        f[lay.PERIOD] = control_period
        f[lay.LSB] = sensors.adc_lsb
        f[lay.SIGMA] = sensors.current_noise_std
        n[lay.DELAY] = actuation_delay_steps
        n[lay.PWM] = 1 if pwm else 0
        n[lay.CODE_MIN] = sensors.adc_code_min
        n[lay.CODE_MAX] = sensors.adc_code_max
        n[lay.ENC_COUNTS] = sensors.encoder_counts
        self.safety = safety if safety is not None else SafetyParams()
        self.faults = faults if faults is not None else PlantFaultSchedule()
        self._fault_runner: FaultRunner | None = None
        f[lay.I_TRIP] = self.safety.i_trip
        f[lay.OMEGA_TRIP] = self.safety.omega_trip
        n[lay.SAFE_MODE] = 1 if self.safety.safe_state is SafeState.FREEWHEEL else 0
        self.dc_link = dc_link
        if dc_link is not None:
            n[lay.DCL] = 1
            n[lay.DC_RECT] = 1 if dc_link.rectifier else 0
            f[lay.DC_C] = dc_link.capacitance
            f[lay.DC_RS] = dc_link.r_source
            f[lay.DC_UTRIP] = dc_link.u_trip
            f[lay.DC_UCH] = dc_link.u_chopper
            f[lay.DC_RCH] = dc_link.r_chopper
        self._rows: FloatBuffer = float_buffer(0)
        self._room = 0
        self._started = False
        if JIT:  # compile (or load) the step now, not at the first command
            self._warm_up()

    def _warm_up(self) -> None:
        f, n = float_buffer(self.plant.f), np.array(self.plant.n)
        n[lay.NOISE_END] = n[lay.NOISE_OFF] = n[lay.NOISE_POS] = len(f)
        f = grown(f, len(f) + 2)
        rows = float_buffer(2 * lay.ROW_WIDTH)
        samples = float_buffer(self._samples_per_step * lay.SAMPLE_WIDTH)
        half = (DUTY_CODE_MAX + 1) // 2
        emulator_step(f, n, samples, rows, 0, half, half, half, ENABLED)

    def idle_command(self) -> Command:
        """The command applied before the first one arrives: vector 000, or 50 % duty on
        every leg (PWM)."""
        if self.pwm:
            half = (DUTY_CODE_MAX + 1) // 2
            return PwmCommand(counter=0, duty_a_code=half, duty_b_code=half, duty_c_code=half)
        return GateCommand(counter=0, vector=0)

    @property
    def started(self) -> bool:
        """True once :meth:`start` ran (rows and samples exist to drain)."""
        return self._started

    @property
    def steps(self) -> int:
        """Control periods simulated so far."""
        return int(self.plant.n[lay.K])

    @property
    def buffers(self) -> PlantBuffers:
        """The buffers :func:`emulator_step` advances (valid until the next :meth:`reserve`)."""
        return PlantBuffers(self.plant.f, self.plant.n, self.plant.sample_table, self._rows)

    @property
    def log(self) -> PlantLog:
        """The rows not yet drained: read-only array columns (a snapshot)."""
        n = self.plant.n
        table = table_columns(self._rows, self.pending_rows, lay.ROW_WIDTH)
        cols = {name: table[:, i] for i, name in enumerate(lay.ROW_FIELDS)}
        cols["encoder"] = cols["encoder"].astype(np.int64)
        cols["vector"] = cols["vector"].astype(np.int64)
        cols["latch"] = cols["latch"].astype(np.int64)
        return PlantLog(**cols, leg_transitions=int(n[lay.LEG_TRANS]))  # type: ignore[arg-type]

    @property
    def measurement(self) -> Measurement:
        """The latest measurement (RuntimeError before :meth:`start`)."""
        if not self._started:
            raise RuntimeError("call start() before step()")
        n = self.plant.n
        return Measurement(counter=int(n[lay.K]) & 0xFF, i_a_code=int(n[lay.MEAS]),
                           i_b_code=int(n[lay.MEAS + 1]), encoder_count=int(n[lay.MEAS + 2]))

    def reserve(self, steps: int) -> None:
        """Make room (rows, samples, sensor noise) for ``steps`` more steps without growing."""
        plant = self.plant
        n = plant.n
        rows_need = (self.pending_rows + steps) * lay.ROW_WIDTH
        if len(self._rows) < rows_need:
            self._rows = grown(self._rows, max(rows_need, 2 * len(self._rows)))
        plant.reserve_samples(steps * self._samples_per_step)
        if self._sigma > 0.0:
            pos, end, off = int(n[lay.NOISE_POS]), int(n[lay.NOISE_END]), int(n[lay.NOISE_OFF])
            need = 2 * (steps + 1)  # one more measurement: start() measures before stepping
            if end - pos < need:
                left = list(plant.f[pos:end])
                fresh: list[float] = []
                while len(left) + len(fresh) < need:
                    fresh.extend(self._rng.standard_normal(NOISE_BLOCK).tolist())
                values = list(plant.f[:off]) + left + fresh
                plant.f = float_buffer(values)
                n[lay.NOISE_POS] = off
                n[lay.NOISE_END] = len(values)
        self._room = steps

    def start(self) -> Measurement:
        """Reset to standstill at t = 0 and return measurement 0."""
        plant = self.plant
        plant.reset()
        n = plant.n
        n[lay.K] = 0
        n[lay.ROWS] = 0
        n[lay.ROW_BASE] = 0
        n[lay.LEGS] = 0
        n[lay.LEG_TRANS] = 0
        n[lay.TOPO] = TOPO_THREE
        n[lay.LATCH] = 0
        n[lay.TRIP_K] = -1
        n[lay.SAFE_NOW] = 0
        n[lay.REARM] = 0
        n[lay.PEND_EN] = ENABLED
        plant.f[lay.TRIP_T] = math.nan
        plant.f[lay.PAIR_I] = 0.0
        idle = self.idle_command()
        if isinstance(idle, GateCommand):
            n[lay.PEND], n[lay.PEND + 1], n[lay.PEND + 2], n[lay.PEND + 3] = idle.vector, 0, 0, 0
        else:
            n[lay.PEND] = 0
            n[lay.PEND + 1], n[lay.PEND + 2], n[lay.PEND + 3] = (
                idle.duty_a_code, idle.duty_b_code, idle.duty_c_code)
        self._rows = float_buffer(_RESERVE_STEPS * lay.ROW_WIDTH)  # earlier logs stay valid
        self.reserve(_RESERVE_STEPS)
        self._start_faults()
        measure(plant.f, n)
        self._started = True
        return self.measurement

    @property
    def pending_rows(self) -> int:
        """Rows in the row table (logged and not yet drained)."""
        n = self.plant.n
        return int(n[lay.ROWS]) - int(n[lay.ROW_BASE])

    @property
    def intervals(self) -> dict[str, int]:
        """Constant-voltage intervals advanced since :meth:`start` (``metrics.json``
        ``plant_intervals``): ``{"closed_form": n, "integrator": n}``."""
        return self.plant.intervals

    @property
    def leg_transitions(self) -> int:
        """Inverter leg transitions since :meth:`start`."""
        return int(self.plant.n[lay.LEG_TRANS])

    def drain(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The pending rows ``(n, ROW_WIDTH)`` and samples ``(m, SAMPLE_WIDTH)`` as copies.

        Both tables start over, so memory stays flat over a long run streamed in
        chunks; the physics (and so every value recorded) is unaffected.
        """
        count = self.pending_rows
        rows = np.array(table_columns(self._rows, count, lay.ROW_WIDTH))
        self.plant.n[lay.ROW_BASE] = int(self.plant.n[lay.ROWS])
        return rows, self.plant.drain_samples()

    def advanced(self, steps: int) -> None:
        """Account for ``steps`` steps run directly on :attr:`buffers` (offline loop)."""
        self._room -= steps

    # ---------------------------------------------------------------- faults
    def _start_faults(self) -> None:
        f, n = self.plant.f, self.plant.n
        for j in range(2):
            f[lay.FI_GAIN + j] = 1.0
            f[lay.FI_OFFSET + j] = 0.0
            f[lay.FI_NOISE + j] = 0.0
            f[lay.FI_STUCK + j] = math.nan
        f[lay.T_EXTRA] = 0.0
        f[lay.U_DC] = self.inverter.u_dc  # the link starts charged to the supply
        f[lay.DC_SRC] = self.inverter.u_dc
        n[lay.DC_CHOP] = 0
        for name in (lay.LEG_FAULT, lay.LEG_FAULT + 1, lay.LEG_FAULT + 2, lay.SENSOR_FAULT,
                     lay.ENC_FAULT, lay.ENC_OFFSET, lay.STALL):
            n[name] = 0
        self._fault_runner = None
        if self.faults:
            self._fault_runner = FaultRunner(
                self.faults, self.control_period, self.inverter.u_dc,
                supply=lay.DC_SRC if self.dc_link is not None else lay.U_DC)
            self._fault_runner.update(-1, f, n)  # the sensors of measurement 0

    def next_fault_step(self) -> float:
        """The next step at which :meth:`apply_faults` must run (inf = none)."""
        runner = self._fault_runner
        return math.inf if runner is None else runner.next_step

    def apply_faults(self) -> None:
        """Write the faults of the coming step into the buffers when due (the offline
        loop calls it between its compiled chunks; :meth:`step` calls it itself)."""
        runner = self._fault_runner
        k = int(self.plant.n[lay.K])
        if runner is not None and k >= runner.next_step:
            runner.update(k, self.plant.f, self.plant.n)

    # ------------------------------------------------------------ protection
    @property
    def latch_cause(self) -> LatchCause:
        """What has latched the safe state (``LatchCause.NONE`` while not latched)."""
        return LatchCause(int(self.plant.n[lay.LATCH]))

    @property
    def latched(self) -> bool:
        """True while the safe state is latched."""
        return int(self.plant.n[lay.LATCH]) != 0

    @property
    def latch_time(self) -> float | None:
        """Simulated time (s) of the first latch since start or reset; None if none."""
        t = float(self.plant.f[lay.TRIP_T])
        return None if math.isnan(t) else t

    @property
    def latch_step(self) -> int | None:
        """Control step in which the first latch happened; None if none."""
        k = int(self.plant.n[lay.TRIP_K])
        return None if k < 0 else k

    def latch(self, cause: LatchCause) -> None:
        """Latch the safe state now (before the next step), e.g. on a watchdog trip."""
        latch(self.plant.f, self.plant.n, int(cause), self.plant.t)

    def arm_release(self) -> None:
        """The bench enables the drive (its ``DriveControl`` Enable takes effect now): the
        next applied command with ``enable`` = 1 releases a latch caused by nothing but the
        drive's disable (``enable`` = 0, :data:`LatchCause.DISABLE`). Trips (over-current,
        over-speed, watchdog, faults) stay latched until ``BenchControl RESET``, and a
        firmware alone never releases anything."""
        self.plant.n[lay.REARM] = 1

    def reset_latch(self) -> None:
        """Clear the latch (``BenchControl RESET``): the next step obeys its command."""
        n = self.plant.n
        n[lay.LATCH] = 0
        n[lay.TRIP_K] = -1
        self.plant.f[lay.TRIP_T] = math.nan

    @property
    def phase_currents(self) -> tuple[float, float, float]:
        """True phase currents i_a, i_b, i_c now (A; exactly 0 in an open phase)."""
        i_a, i_b, i_c = phase_currents(self.plant.f, self.plant.n)
        return float(i_a), float(i_b), float(i_c)

    def step(self, command: Command, *, safe_tick: bool = False) -> Measurement:
        """Take the command answering the latest measurement, advance one period.

        ``command.enable`` False latches the safe state; ``safe_tick`` applies the safe
        state's physics for this one period without latching (a missed real-time command
        under ``missed_command = "safe"``). Returns the measurement at the end of the
        period.
        """
        if not self._started:
            raise RuntimeError("call start() before step()")
        if isinstance(command, GateCommand):
            if self.pwm:
                raise TypeError(f"this plant takes PwmCommand, got {type(command).__name__}")
            vector, a, b, c = command.vector, 0, 0, 0
        elif isinstance(command, PwmCommand):
            if not self.pwm:
                raise TypeError(f"this plant takes GateCommand, got {type(command).__name__}")
            vector, a, b, c = 0, command.duty_a_code, command.duty_b_code, command.duty_c_code
        else:
            kind = "PwmCommand" if self.pwm else "GateCommand"
            raise TypeError(f"this plant takes {kind}, got {type(command).__name__}")
        if self._room <= 0:
            self.reserve(_RESERVE_STEPS)
        plant = self.plant
        if self._fault_runner is not None:
            self.apply_faults()
        enable = ENABLED if getattr(command, "enable", True) else DISABLE
        if safe_tick and enable == ENABLED:
            enable = SAFE_TICK
        code_a, code_b, enc = emulator_step(plant.f, plant.n, plant.sample_table, self._rows,
                                            vector, a, b, c, enable)
        self._room -= 1
        # positional (counter, i_a_code, i_b_code, encoder_count): ~0.15 µs less per step
        return Measurement(int(plant.n[lay.K]) & 0xFF, code_a, code_b, enc)
