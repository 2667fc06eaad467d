"""The drive around the controller: the CiA 402 state machine and the motion program.

A real servo drive does not generate its own working cycle: a PLC or motion controller
enables it and sends it moves. :class:`Drive` wraps a firmware (:mod:`firmware_model.firmware`,
:mod:`firmware_model.foc`) with

* the CiA 402 drive state machine (device control; the transition table is
  :func:`firmware_model.cia402.transition`, shared with the CANopen device)::

      SWITCH_ON_DISABLED --shutdown (2)--> READY_TO_SWITCH_ON --switch on (3)--> SWITCHED_ON
      READY_TO_SWITCH_ON, SWITCHED_ON --enable (3+4, 4)--> OPERATION_ENABLED
      OPERATION_ENABLED --switch on (5)--> SWITCHED_ON --shutdown (6)--> READY_TO_SWITCH_ON
      OPERATION_ENABLED --shutdown (8)--> READY_TO_SWITCH_ON
      any but FAULT --disable (7, 9, 10, 12)--> SWITCH_ON_DISABLED
      OPERATION_ENABLED --quick stop (11)--> QUICK_STOP_ACTIVE --(standstill)--> SWITCH_ON_DISABLED
      READY_TO_SWITCH_ON, SWITCHED_ON --quick stop (7, 10)--> SWITCH_ON_DISABLED
      any --fault (13)--> FAULT_REACTION_ACTIVE --(next step, 14)--> FAULT
      FAULT --fault reset (15)--> SWITCH_ON_DISABLED

  The bench's ``enable`` does transitions 3+4 in one step (READY_TO_SWITCH_ON or
  SWITCHED_ON -> OPERATION_ENABLED); from SWITCH_ON_DISABLED it passes READY_TO_SWITCH_ON
  in the same step (2, then 3+4: controlword 0x06 then 0x0F). Only OPERATION_ENABLED and
  QUICK_STOP_ACTIVE run the controller; in every other state the drive answers each
  measurement with the disabled command (vector 000 / 50 % duties), keeps its time base
  and follows the encoder. A fault (a trip, the watchdog) enters FAULT_REACTION_ACTIVE at
  once; its reaction is to stop driving the inverter (0x605E = 0, disable drive function),
  done with the next measurement, which enters FAULT.
* the motion program: :data:`MotionMove` entries (velocity moves as today's ramps, position
  moves with velocity and acceleration limits, CiA 402 profile position / ODrive
  ``input_pos`` conventions), each starting at an exact control step, from which the
  firmware's reference generator is rebuilt. A move must arrive before its start step
  (the bench's sequencer sends it ahead); one that arrives later starts at once and is
  counted in :attr:`Drive.late_moves`.

(Re-)enabling at step ``k > 0`` restarts the estimator from the measurement and holds the
reference at the measured position (no jump, CiA 402 "position demand = actual"); the
first enable at step 0 starts exactly as the firmware always did, so a run that is enabled
at step 0 and given the paper's moves reproduces the paper runs bit for bit.

Everything is deterministic and pure: commands and moves take effect at the steps they
name, whatever the transport.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from firmware_model.cia402 import Control, DriveState, transition
from firmware_model.config import Move, PositionMove, ProfileReset

if TYPE_CHECKING:
    from firmware_model.firmware import Firmware
    from firmware_model.signals import Command, Measurement

IMMEDIATE = -1
"""``start_step`` of a move or command that takes effect at the next step it is seen."""


__all__ = ["IMMEDIATE", "Drive", "DriveCommand", "DriveState", "MotionMove",
           "PositionMoveCommand", "StateCommand", "Transition", "VelocityMove"]


class DriveCommand(enum.Enum):
    """Device-control commands (controlword), as the ``DriveControl`` frame's ``Command``."""

    NOP = 0
    SHUTDOWN = 1
    """-> READY_TO_SWITCH_ON (power stage still off)."""
    ENABLE = 2
    """-> OPERATION_ENABLED (switch on + enable operation)."""
    DISABLE = 3
    """-> SWITCH_ON_DISABLED (disable voltage: the firmware stops driving the inverter)."""
    QUICK_STOP = 4
    """Decelerate to standstill with the quick-stop deceleration, then SWITCH_ON_DISABLED."""
    FAULT_RESET = 5
    """FAULT -> SWITCH_ON_DISABLED."""
    SWITCH_ON = 6
    """READY_TO_SWITCH_ON -> SWITCHED_ON (power stage on, not driven), or
    OPERATION_ENABLED -> SWITCHED_ON (disable operation)."""


_CONTROL = {DriveCommand.SHUTDOWN: Control.SHUTDOWN, DriveCommand.ENABLE: Control.ENABLE_OPERATION,
            DriveCommand.DISABLE: Control.DISABLE_VOLTAGE,
            DriveCommand.QUICK_STOP: Control.QUICK_STOP,
            DriveCommand.FAULT_RESET: Control.FAULT_RESET,
            DriveCommand.SWITCH_ON: Control.SWITCH_ON}
"""The CiA 402 device-control command of each ``DriveControl`` command."""


@dataclass(frozen=True, slots=True, kw_only=True)
class VelocityMove:
    """Ramp the speed with ``|alpha|`` (rad/s^2) to ``omega_target`` (rad/s) from ``start_step``."""

    start_step: int
    omega_target: float
    alpha: float


@dataclass(frozen=True, slots=True, kw_only=True)
class PositionMoveCommand:
    """Go to ``theta_target`` (rad, absolute, multi-turn) from ``start_step``.

    Trapezoidal profile: at most ``omega_max`` (rad/s) and ``alpha`` (rad/s^2, acceleration
    and deceleration), ending at standstill on the target.
    """

    start_step: int
    theta_target: float
    omega_max: float
    alpha: float


MotionMove = VelocityMove | PositionMoveCommand
"""A move as the firmware receives it (values already quantised as the DBC carries them)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class StateCommand:
    """A device-control command taking effect at ``start_step`` (or IMMEDIATE)."""

    command: DriveCommand
    start_step: int = IMMEDIATE


@dataclass(frozen=True, slots=True, kw_only=True)
class Transition:
    """One state change of the drive: at which step, from, to, and why."""

    step: int
    old: DriveState
    new: DriveState
    cause: str


_RUNNING = (DriveState.OPERATION_ENABLED, DriveState.QUICK_STOP_ACTIVE)


class Drive:
    """A firmware behind a drive state machine, executing received moves.

    Parameters
    ----------
    firmware : Firmware
        The controller (its reference profile is rebuilt from the program).
    quick_stop_alpha : float
        Quick-stop deceleration, rad/s^2.
    initial : DriveState
        Start state (SWITCH_ON_DISABLED: a drive that waits for ``enable``).

    Examples
    --------
    >>> from firmware_model.config import ControllerKind, FirmwareConfig, MotorModel
    >>> from firmware_model.firmware import build_firmware
    >>> from firmware_model.signals import Measurement
    >>> from firmware_model.weights import WeightReading, paper_weights
    >>> m = MotorModel(r_s=0.12, l_d=3.3e-4, l_q=3.3e-4, psi_p=0.07 / 7.5, p=5,
    ...                j_rotor=5.88e-4, b_visc=1e-4)
    >>> cfg = FirmwareConfig(kind=ControllerKind.MPC_POSITION, motor=m,
    ...                      weights=paper_weights(WeightReading.ELECTRICAL, 5))
    >>> drive = Drive(build_firmware(cfg))
    >>> drive.step(Measurement(0, 0, 0, 0)).vector, drive.state.name
    (0, 'SWITCH_ON_DISABLED')
    >>> drive.command(StateCommand(command=DriveCommand.ENABLE, start_step=1))
    >>> _ = drive.step(Measurement(1, 0, 0, 0)); drive.state.name
    'OPERATION_ENABLED'
    """

    def __init__(self, firmware: Firmware, *, quick_stop_alpha: float = 4500.0,
                 initial: DriveState = DriveState.SWITCH_ON_DISABLED) -> None:
        if not quick_stop_alpha > 0.0:
            raise ValueError(f"quick_stop_alpha must be > 0, got {quick_stop_alpha!r}")
        self.firmware = firmware
        self.quick_stop_alpha = quick_stop_alpha
        self.state = initial
        self.period = firmware.config.control_period
        self._offset = firmware.config.encoder_offset
        self.program: list[Move | PositionMove | ProfileReset] = []
        self.moves: list[MotionMove] = []
        """Moves received, with resolved start steps, in arrival order."""
        self.transitions: list[Transition] = []
        self.late_moves = 0
        self.fault_cause = ""
        self._pending: list[StateCommand] = []
        self._quick_stop_end = -1
        self._ever_enabled = False
        self._profile_dirty = False
        self._now = 0
        """The step being handled (or the last one handled)."""
        firmware.set_profile(())

    # ------------------------------------------------------------------ inputs
    @property
    def k(self) -> int:
        """The step the next measurement is handled as (the firmware's time base)."""
        return self.firmware.steps

    @property
    def running(self) -> bool:
        """True while the controller drives the inverter."""
        return self.state in _RUNNING

    def command(self, cmd: StateCommand) -> None:
        """Queue a state command; it takes effect before the step it names."""
        step = self.k if cmd.start_step == IMMEDIATE else cmd.start_step
        self._pending.append(StateCommand(command=cmd.command, start_step=max(step, self.k)))
        self._pending.sort(key=lambda c: c.start_step)  # stable: arrival order within a step

    def submit(self, move: MotionMove) -> None:
        """Add a move to the program (IMMEDIATE: from the next step)."""
        k = self.k
        start = k if move.start_step == IMMEDIATE else move.start_step
        if start < k:  # arrived after its start: executes from now, and counts
            self.late_moves += 1
            start = k
        if isinstance(move, VelocityMove):
            resolved: MotionMove = VelocityMove(start_step=start,
                                                omega_target=move.omega_target,
                                                alpha=move.alpha)
            entry: Move | PositionMove = Move(start=start * self.period,
                                              omega_target=move.omega_target, alpha=move.alpha)
        else:
            resolved = PositionMoveCommand(start_step=start, theta_target=move.theta_target,
                                           omega_max=move.omega_max, alpha=move.alpha)
            # targets are in the encoder's frame; the profile runs in the firmware's
            entry = PositionMove(start=start * self.period,
                                 theta_target=move.theta_target + self._offset,
                                 omega_max=move.omega_max, alpha=move.alpha)
        self.moves.append(resolved)
        self._add(entry)

    def stream(self, theta: float, omega: float = 0.0) -> None:
        """A cyclic synchronous set-point: from the next step the reference runs from
        ``theta`` (rad, encoder frame) at ``omega`` (rad/s), replacing the whole program
        (the next set-point replaces it in turn, so the program stays one entry long)."""
        self.program = [ProfileReset(start=self.k * self.period, theta=theta + self._offset,
                                     omega=omega)]
        self._profile_dirty = True

    def reference(self, k: int | None = None) -> tuple[float, float, float]:
        """The program's reference (theta in the encoder frame, omega, alpha) at step ``k``
        (default: the next step)."""
        from firmware_model.ramp import RampGenerator  # noqa: PLC0415  (cycle-free, rare)

        t = (self.k if k is None else k) * self.period
        theta, omega, alpha = RampGenerator(tuple(self.program),
                                            theta0=self._offset).reference(t)
        return theta - self._offset, omega, alpha

    def fault(self, cause: str) -> None:
        """A detected fault (the power stage tripped, ...): FAULT_REACTION_ACTIVE at once
        (between steps), FAULT with the next step (the reaction: the inverter not driven)."""
        if self.state not in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE):
            self.fault_cause = cause
            self._go(DriveState.FAULT_REACTION_ACTIVE, cause, self.k)

    # -------------------------------------------------------------------- step
    def next_event(self) -> int | None:
        """The next step (> the current one) at which the drive changes by itself."""
        k = self.k
        steps = [c.start_step for c in self._pending if c.start_step > k]
        if self._quick_stop_end > k:
            steps.append(self._quick_stop_end)
        return min(steps) if steps else None

    def prepare(self, meas: Measurement, periods: int = 1) -> bool:
        """Apply what is due at this step (before the firmware handles ``meas``).

        ``periods`` = control periods since the previous measurement (the counter time
        base: a gap of n lost measurements is n + 1); the step handled is then
        :attr:`k` ``+ periods - 1`` and everything due until it applies now. Returns True
        when the controller runs this step. :meth:`step` calls it; a loop that runs the
        firmware's kernel itself calls it, then the kernel, and :meth:`idle` when it
        returns False.
        """
        k = self.k + periods - 1
        self._now = k
        if self.state is DriveState.FAULT_REACTION_ACTIVE:
            self._go(DriveState.FAULT, "fault reaction finished (disable drive function)")
        if self.state is DriveState.QUICK_STOP_ACTIVE and k >= self._quick_stop_end:
            self._go(DriveState.SWITCH_ON_DISABLED, "quick stop: standstill reached")
        while self._pending and self._pending[0].start_step <= k:
            self._apply(self._pending.pop(0).command, meas)
        if self._profile_dirty:
            self.firmware.set_profile(self.program)
            self._profile_dirty = False
        return self.running

    def step(self, meas: Measurement, periods: int = 1) -> Command:
        """Handle one measurement (``periods`` as :meth:`prepare`): the controller's
        command, or the disabled one."""
        if self.prepare(meas, periods):
            return self.firmware.step(meas, periods)
        return self.firmware.idle(meas, periods)

    def idle(self, meas: Measurement, periods: int = 1) -> Command:
        """The disabled answer to ``meas`` (time base and encoder kept)."""
        return self.firmware.idle(meas, periods)

    @property
    def executed_profile(self) -> list[tuple[float, float, float, float]]:
        """The reference segments executed, in the encoder's frame (what tracking errors
        against the true plant position are computed from)."""
        off = self._offset
        return [(t, th - off if off else th, w, a) for t, th, w, a in self.firmware.profile]

    # --------------------------------------------------------------- internals
    def _add(self, entry: Move | PositionMove | ProfileReset) -> None:
        # stable by start; a reset goes before the moves that start at the same instant
        self.program.append(entry)
        self.program.sort(key=lambda e: (e.start, 0 if isinstance(e, ProfileReset) else 1))
        self._profile_dirty = True

    def _go(self, new: DriveState, cause: str, step: int | None = None) -> None:
        at = self._now if step is None else step
        self.transitions.append(Transition(step=at, old=self.state, new=new, cause=cause))
        self.state = new

    def _apply(self, cmd: DriveCommand, meas: Measurement) -> None:
        if cmd is DriveCommand.NOP:
            return
        s = self.state
        control = _CONTROL[cmd]
        if cmd is DriveCommand.ENABLE and s is DriveState.SWITCH_ON_DISABLED:
            self._go(DriveState.READY_TO_SWITCH_ON, "enable: shutdown (2)")
            s = self.state
        new = transition(s, control)
        if new is s:
            return
        if new is DriveState.OPERATION_ENABLED:
            self._enable(meas)
        elif new is DriveState.QUICK_STOP_ACTIVE:
            self._quick_stop()
        else:
            self._go(new, control.value)

    def _enable(self, meas: Measurement) -> None:
        k = self._now
        if self._ever_enabled or k > 0:
            # restart the estimator at this measurement and hold where the rotor is
            theta = self.firmware.restart(meas)
            self._add(ProfileReset(start=k * self.period, theta=theta))
        self._ever_enabled = True
        self._go(DriveState.OPERATION_ENABLED, "enable operation")

    def _quick_stop(self) -> None:
        k = self._now
        t = k * self.period
        from firmware_model.ramp import RampGenerator  # noqa: PLC0415  (cycle-free, rare)

        omega = RampGenerator(tuple(self.program), theta0=self._offset).reference(t)[1]
        self._add(Move(start=t, omega_target=0.0, alpha=self.quick_stop_alpha))
        self._quick_stop_end = k + max(1, math.ceil(abs(omega) / self.quick_stop_alpha
                                                    / self.period - 1e-9))
        self._go(DriveState.QUICK_STOP_ACTIVE, "quick stop")
