"""The bench's motion controller: the scenario's moves and drive commands, timed by step.

A scenario names its moves and commands in seconds; the sequencer turns them into
:data:`~firmware_model.drive.MotionMove` and :class:`~firmware_model.drive.StateCommand`
items with exact start control steps (``round(t / control_period)``), quantised as the
DBC carries them, each to be sent :data:`LEAD_STEPS` steps ahead of its start. The plant
node sends an item's frames right before the measurement of its send step; the offline
loop hands the same item to the drive at the same step. So the firmware receives the
same moves before the same measurements in every mode, and executes them from the same
steps: lockstep stays equal to offline bit for bit.

A scenario without ``[[commands]]`` enables the drive at step 0 (the paper runs).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from firmware_model.config import Move
from firmware_model.drive import (
    Drive,
    DriveCommand,
    MotionMove,
    PositionMoveCommand,
    StateCommand,
    VelocityMove,
)
from hil.errors import ConfigError
from hil.link.motion import MoveRangeError

if TYPE_CHECKING:
    from hil.config import BenchConfig
    from hil.link.codec import Codec

LEAD_STEPS = 20
"""Items are sent this many control steps before they start (the firmware evaluates its
references up to two steps ahead; 20 leaves margin for a real drive's receive path)."""


@dataclass(frozen=True, slots=True)
class Scheduled:
    """One item to send before the measurement of ``send_step``."""

    send_step: int
    item: MotionMove | StateCommand


def schedule(config: BenchConfig, codec: Codec) -> list[Scheduled]:
    """The scenario's items in sending order (send step, then start step).

    Raises
    ------
    ConfigError
        A move value the DBC cannot carry (naming the scenario and the move).
    """
    period = config.control_period
    source = str(config.scenario.source or config.path or config.name)
    entries: list[tuple[int, int, MotionMove | StateCommand]] = []
    commands = config.scenario.commands
    if not commands:
        entries.append((0, 0, StateCommand(command=DriveCommand.ENABLE, start_step=0)))
    for c in commands:
        step = round(c.at / period)
        entries.append((step, 0, StateCommand(command=c.command, start_step=step)))
    for i, m in enumerate(config.scenario.moves):
        step = round(m.start / period)
        move: MotionMove
        if isinstance(m, Move):
            move = VelocityMove(start_step=step, omega_target=m.omega_target, alpha=m.alpha)
        else:
            move = PositionMoveCommand(start_step=step, theta_target=m.theta_target,
                                       omega_max=m.omega_max, alpha=m.alpha)
        try:
            move = codec.motion.quantise(move)
        except MoveRangeError as exc:
            raise ConfigError(f"{source}: moves[{i}]: {exc}") from exc
        entries.append((step, 1, move))
    entries.sort(key=lambda e: (e[0], e[1]))
    return [Scheduled(send_step=max(0, step - LEAD_STEPS), item=item)
            for step, _kind, item in entries]


def enable_steps(items: list[Scheduled]) -> list[int]:
    """Start steps of the scenario's Enable commands, in order. At each, the bench's side
    arms the plant's release of a disable latch (:meth:`~hil.plant.emulator.PlantEmulator.
    arm_release`): a disabled drive commands ``enable`` = 0 and the plant latches its safe
    state; the bench enabling the drive again lets its next enabled command through."""
    return sorted(s.item.start_step for s in items if isinstance(s.item, StateCommand)
                  and s.item.command is DriveCommand.ENABLE)


def deliver(drive: Drive, item: MotionMove | StateCommand) -> None:
    """Hand one received item to the drive."""
    if isinstance(item, StateCommand):
        drive.command(item)
    else:
        drive.submit(item)


def drive_report(drive: Drive) -> dict[str, Any]:
    """``drive.json``: final state, transitions (with times), moves executed, late moves."""
    period = drive.period
    return {
        "state": drive.state.name,
        "initial_state": "SWITCH_ON_DISABLED",
        "transitions": [{"step": t.step, "t_s": t.step * period, "from": t.old.name,
                         "to": t.new.name, "cause": t.cause} for t in drive.transitions],
        "moves": [{"kind": "velocity" if isinstance(m, VelocityMove) else "position",
                   "start_step": m.start_step, "start_s": m.start_step * period,
                   **({"omega_target_rad_s": m.omega_target, "alpha_rad_s2": m.alpha}
                      if isinstance(m, VelocityMove) else
                      {"theta_target_rad": m.theta_target, "omega_max_rad_s": m.omega_max,
                       "alpha_rad_s2": m.alpha})} for m in drive.moves],
        "late_moves": drive.late_moves,
        "fault_cause": drive.fault_cause or None,
    }
