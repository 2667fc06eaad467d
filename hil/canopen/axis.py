"""The axis behind the CANopen face: the bench's plant and firmware, stepped in-process.

:class:`Axis` is the offline loop of :func:`hil.runtime.offline.simulate` cut into pieces a
device can call: the same :class:`~hil.plant.emulator.PlantEmulator` (built by
:func:`~hil.runtime.offline.build_plant` from the config, physical faults included), the
same firmware behind the same :class:`~firmware_model.drive.Drive`, the same compiled loop
(:func:`~hil.runtime.offline.run_steps`) for the stretches in which the controller runs and
one step at a time otherwise. It knows nothing of CANopen: it takes moves in SI units
(rad, rad/s, rad/s² in the encoder's frame) and reports positions as encoder counts.

Everything is deterministic: the same calls in the same order give the same bits.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from firmware_model.drive import (
    IMMEDIATE,
    Drive,
    DriveCommand,
    PositionMoveCommand,
    StateCommand,
    VelocityMove,
)
from firmware_model.firmware import build_firmware
from firmware_model.jit import JIT, float_buffer, int_buffer
from firmware_model.sensors import EncoderUnwrapper
from hil.plant import layout as lay
from hil.plant.params import LatchCause
from hil.runtime.offline import RECORD_WIDTH, build_plant, kernel_state, run_steps
from hil.store.records import RECORD_COLUMNS

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from hil.config import BenchConfig
    from hil.runtime.offline import RunSink

CHUNK = 200
"""Most steps per call of the compiled loop (its record buffers are this long); the encoder
is unwrapped after each, so the axis may turn up to half a revolution per chunk (628 rad/s
at T_s = 25 µs)."""


class Axis:
    """Plant + firmware + drive of one config, advanced by whole control steps.

    Parameters
    ----------
    config : BenchConfig
        Motor, inverter, sensors, controller, safety, load profile and faults (times from
        the axis' start). The scenario's moves and duration are not used.
    sink : RunSink, optional
        Where the plant rows, samples and firmware record go (``hil.runtime.offline``'s
        :class:`~hil.runtime.offline.FileSink` writes the usual run tables).
    """

    def __init__(self, config: BenchConfig, sink: RunSink | None = None) -> None:
        self.config = config
        self.period = config.control_period
        self.counts = config.sensors.encoder_counts
        self.plant = build_plant(config)
        self.firmware = build_firmware(config.firmware)
        self.drive = Drive(self.firmware, quick_stop_alpha=config.firmware.quick_stop_alpha)
        self.sink = sink
        self._ws, self._iw, self._foc = kernel_state(self.firmware)
        self._record = float_buffer(CHUNK * RECORD_WIDTH)
        self._step_ns = int_buffer(CHUNK)
        self._clock = int_buffer(2)
        self._unwrap = EncoderUnwrapper(self.counts)
        if JIT:  # compile (or load) the loop now, before the node answers anyone: zero steps
            buf = self.plant.buffers
            run_steps(buf.f, buf.n, buf.samples, buf.rows, float_buffer(self._ws),
                      int_buffer(self._iw), self._record, self._step_ns, self._clock,
                      self._foc, 0, 0, 0)
        self.plant.start()
        self.count = self._unwrap.update(self.plant.measurement.encoder_count)
        """Multi-turn encoder count of the latest measurement (position actual, increments)."""

    # ---------------------------------------------------------------- readouts
    @property
    def k(self) -> int:
        """Control steps simulated."""
        return self.plant.steps

    @property
    def t(self) -> float:
        """Simulated time, s."""
        return self.k * self.period

    @property
    def theta_true(self) -> float:
        """The plant's true mechanical angle, rad (multi-turn)."""
        return float(self.plant.plant.f[lay.THETA])

    @property
    def omega_hat(self) -> float:
        """The firmware's speed estimate, rad/s."""
        return self.firmware.log.omega_hat

    @property
    def torque_hat(self) -> float:
        """Torque the firmware believes the motor gives (k_t * i_q estimate), N*m."""
        return self.config.firmware.motor.k_t * self.firmware.log.i_q_hat if \
            self.drive.running else 0.0

    @property
    def theta_demand(self) -> float:
        """The reference the firmware follows at the next step, rad (encoder frame)."""
        return self.drive.reference()[0]

    @property
    def omega_demand(self) -> float:
        """The speed reference at the next step, rad/s."""
        return self.drive.reference()[1]

    @property
    def rad_per_count(self) -> float:
        """One encoder increment, rad."""
        return 2.0 * math.pi / self.counts

    @property
    def latch_cause(self) -> LatchCause:
        """Why the power stage latched its safe state (NONE: it did not, or only because
        the drive disabled it)."""
        cause = self.plant.latch_cause
        return LatchCause(cause & ~LatchCause.DISABLE)

    # ---------------------------------------------------------------- commands
    def enable(self) -> None:
        """Power stage on, controller on, holding the rotor where it is."""
        self.plant.arm_release()
        self.drive.command(StateCommand(command=DriveCommand.ENABLE, start_step=IMMEDIATE))

    def disable(self) -> None:
        """Controller off, power stage to its safe state (the drive's disabled command)."""
        self.drive.command(StateCommand(command=DriveCommand.DISABLE, start_step=IMMEDIATE))

    def fault(self, cause: str) -> None:
        """The drive's own fault state (controller off)."""
        self.drive.fault(cause)

    def fault_reset(self) -> None:
        """Leave the firmware's fault and clear the power stage's latch."""
        self.drive.command(StateCommand(command=DriveCommand.FAULT_RESET, start_step=IMMEDIATE))
        self.plant.reset_latch()

    def move_to(self, theta: float, omega_max: float, alpha: float) -> None:
        """Trapezoidal move to ``theta`` (rad, encoder frame) from the next step."""
        self.drive.submit(PositionMoveCommand(start_step=IMMEDIATE, theta_target=theta,
                                              omega_max=omega_max, alpha=alpha))

    def ramp_to(self, omega: float, alpha: float) -> None:
        """Ramp the speed to ``omega`` (rad/s) with ``|alpha|`` (rad/s²) from the next step."""
        self.drive.submit(VelocityMove(start_step=IMMEDIATE, omega_target=omega,
                                       alpha=max(alpha, 1e-9)))

    def stream(self, theta: float, omega: float) -> None:
        """Cyclic set-point: the reference runs from ``theta`` at ``omega`` from the next step."""
        self.drive.stream(theta, omega)

    def stream_ramp(self, theta: float, omega: float, omega_end: float, alpha: float) -> None:
        """Cyclic set-point with an acceleration: from ``theta`` at ``omega``, the speed
        ramped with ``|alpha|`` (rad/s²) to ``omega_end`` (rad/s) and held there (the
        program stays two entries long, whatever the number of set-points)."""
        self.drive.stream(theta, omega)
        self.drive.submit(VelocityMove(start_step=IMMEDIATE, omega_target=omega_end,
                                       alpha=max(abs(alpha), 1e-9)))

    # -------------------------------------------------------------------- step
    def advance(self, steps: int) -> None:
        """Simulate ``steps`` control periods (the drive's state decides what runs).

        Stretches end at ``steps``, :data:`CHUNK`, the plant's next fault step and the
        drive's next event: within one nothing is due, so the drive's commands are applied
        once at its start (:meth:`~firmware_model.drive.Drive.prepare`), then either the
        compiled loop runs it or the disabled answer is given step by step.
        """
        end = self.k + steps
        plant, drive = self.plant, self.drive
        while self.k < end:
            k = self.k
            plant.apply_faults()
            meas = plant.measurement
            running = drive.prepare(meas)
            ends = [end, k + CHUNK, max(k + 1, plant.next_fault_step())]
            event = drive.next_event()
            if event is not None:
                ends.append(event)
            k1 = int(max(k + 1, min(ends)))
            if running:
                plant.reserve(k1 - k)
                buf = plant.buffers
                run_steps(buf.f, buf.n, buf.samples, buf.rows, self._ws, self._iw,
                          self._record, self._step_ns, self._clock, self._foc, 0, k, k1)
                plant.advanced(k1 - k)
            else:
                r, log_of = self._record, self.firmware
                for j in range(k1 - k):
                    command = drive.idle(meas)
                    log = log_of.log
                    i = j * RECORD_WIDTH
                    r[i], r[i + 1], r[i + 2] = log.theta_ref, log.omega_ref, log.theta_hat
                    r[i + 3], r[i + 4], r[i + 5] = log.omega_hat, log.t_load_hat, log.cost
                    self._step_ns[j] = 0
                    meas = plant.step(command)
            self._flush(k1 - k)
            self.count = self._unwrap.update(plant.measurement.encoder_count)

    def _flush(self, steps: int) -> None:
        rows, samples = self.plant.drain()
        if self.sink is None:
            return
        table: NDArray[np.float64] = np.empty((steps, len(RECORD_COLUMNS)))
        table[:, :RECORD_WIDTH] = np.asarray(self._record[: steps * RECORD_WIDTH]).reshape(
            steps, RECORD_WIDTH)
        table[:, RECORD_WIDTH] = np.asarray(self._step_ns[:steps], dtype=np.int64)
        self.sink.write_chunk(rows, samples, table, self.plant.leg_transitions)
