"""The drive state machine and its motion program (pure, no bus)."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_model.config import FirmwareConfig, PositionMove
from firmware_model.drive import (
    IMMEDIATE,
    Drive,
    DriveCommand,
    DriveState,
    PositionMoveCommand,
    StateCommand,
    VelocityMove,
)
from firmware_model.firmware import build_firmware
from firmware_model.ramp import RampGenerator, position_segments
from firmware_model.signals import GateCommand, Measurement
from firmware_model.transforms import state_voltages
from tests.firmware_model.conftest import TestPlant


def _drive(cfg: FirmwareConfig) -> Drive:
    return Drive(build_firmware(cfg), quick_stop_alpha=3000.0)


def _cmd(command: DriveCommand, step: int = IMMEDIATE) -> StateCommand:
    return StateCommand(command=command, start_step=step)


def _run(drive: Drive, plant: TestPlant, steps: int) -> list[int]:
    """Closed loop with the test plant (actuation delay 0)."""
    u = state_voltages(48.0)
    vectors = []
    for _ in range(steps):
        cmd = drive.step(plant.measure())
        assert isinstance(cmd, GateCommand)
        vectors.append(cmd.vector)
        plant.advance(*u[cmd.vector])
    return vectors


def test_states_follow_the_commands_at_their_steps(mpc_config: FirmwareConfig) -> None:
    drive = _drive(mpc_config)
    meas = Measurement(0, 0, 0, 0)
    assert drive.state is DriveState.SWITCH_ON_DISABLED
    drive.command(_cmd(DriveCommand.SHUTDOWN, 2))
    drive.command(_cmd(DriveCommand.ENABLE, 4))
    drive.command(_cmd(DriveCommand.DISABLE, 6))
    seen = []
    for _ in range(8):
        cmd = drive.step(meas)
        seen.append((drive.state, cmd.vector if isinstance(cmd, GateCommand) else None))
        # the power stage is driven (enable = 1) in Operation Enabled only; otherwise the
        # firmware asks for the plant's safe state (enable = 0)
        assert cmd.enable is (drive.state is DriveState.OPERATION_ENABLED)
    states = [s for s, _ in seen]
    assert states == [DriveState.SWITCH_ON_DISABLED] * 2 + [DriveState.READY_TO_SWITCH_ON] * 2 \
        + [DriveState.OPERATION_ENABLED] * 2 + [DriveState.SWITCH_ON_DISABLED] * 2
    # disabled steps answer with the zero vector 000; the time base runs on regardless
    assert all(v == 0 for s, v in seen if s is not DriveState.OPERATION_ENABLED)
    assert drive.k == 8
    assert [(t.step, t.new) for t in drive.transitions] == [
        (2, DriveState.READY_TO_SWITCH_ON), (4, DriveState.OPERATION_ENABLED),
        (6, DriveState.SWITCH_ON_DISABLED)]


def test_fault_latches_until_fault_reset(mpc_config: FirmwareConfig) -> None:
    drive = _drive(mpc_config)
    meas = Measurement(0, 0, 0, 0)
    drive.command(_cmd(DriveCommand.ENABLE))
    drive.step(meas)
    drive.fault("over-current")
    # CiA 402 transition 13 at once; the reaction (stop driving the inverter) is the next
    # step, which ends it in FAULT (14)
    assert drive.state is DriveState.FAULT_REACTION_ACTIVE
    assert not drive.running
    drive.command(_cmd(DriveCommand.ENABLE))  # ignored in FAULT REACTION ACTIVE and FAULT
    cmd = drive.step(meas)
    assert drive.state is DriveState.FAULT
    assert isinstance(cmd, GateCommand)
    assert (cmd.vector, cmd.enable) == (0, False)
    drive.command(_cmd(DriveCommand.ENABLE))
    drive.step(meas)
    assert drive.state is DriveState.FAULT
    drive.command(_cmd(DriveCommand.FAULT_RESET))
    drive.command(_cmd(DriveCommand.ENABLE))
    drive.step(meas)
    assert drive.state is DriveState.OPERATION_ENABLED
    assert [(t.new.name, t.cause) for t in drive.transitions] == [
        ("READY_TO_SWITCH_ON", "enable: shutdown (2)"),
        ("OPERATION_ENABLED", "enable operation"),
        ("FAULT_REACTION_ACTIVE", "over-current"),
        ("FAULT", "fault reaction finished (disable drive function)"),
        ("SWITCH_ON_DISABLED", "fault reset"),
        ("READY_TO_SWITCH_ON", "enable: shutdown (2)"),
        ("OPERATION_ENABLED", "enable operation")]


def test_switched_on_keeps_the_power_stage_undriven(mpc_config: FirmwareConfig) -> None:
    """SWITCHED ON (3 from READY TO SWITCH ON, 5 from OPERATION ENABLED) answers with the
    disabled command; enable from it is transition 4; quick stop in it is 10."""
    drive = _drive(mpc_config)
    meas = Measurement(0, 0, 0, 0)
    drive.command(_cmd(DriveCommand.SWITCH_ON, 1))  # nothing from SWITCH ON DISABLED
    drive.command(_cmd(DriveCommand.SHUTDOWN, 2))
    drive.command(_cmd(DriveCommand.SWITCH_ON, 3))
    drive.command(_cmd(DriveCommand.ENABLE, 5))
    drive.command(_cmd(DriveCommand.SWITCH_ON, 7))  # disable operation
    drive.command(_cmd(DriveCommand.QUICK_STOP, 9))
    enabled = []
    for _ in range(10):
        enabled.append(drive.step(meas).enable)
    assert enabled == [False] * 5 + [True] * 2 + [False] * 3
    assert [(t.step, t.new) for t in drive.transitions] == [
        (2, DriveState.READY_TO_SWITCH_ON), (3, DriveState.SWITCHED_ON),
        (5, DriveState.OPERATION_ENABLED), (7, DriveState.SWITCHED_ON),
        (9, DriveState.SWITCH_ON_DISABLED)]


def test_quick_stop_decelerates_then_disables(mpc_config: FirmwareConfig) -> None:
    dt = mpc_config.t_s
    drive = _drive(mpc_config)
    plant = TestPlant(mpc_config.motor, dt, seed=3)
    drive.command(_cmd(DriveCommand.ENABLE, 0))
    drive.submit(VelocityMove(start_step=0, omega_target=30.0, alpha=3000.0))
    drive.command(_cmd(DriveCommand.QUICK_STOP, 400))  # at 10 ms, 30 rad/s
    _run(drive, plant, 800)
    qs = [t for t in drive.transitions if t.new is DriveState.QUICK_STOP_ACTIVE]
    off = [t for t in drive.transitions if t.new is DriveState.SWITCH_ON_DISABLED]
    assert [t.step for t in qs] == [400]
    # 30 rad/s at 3000 rad/s^2: standstill 10 ms = 400 steps later
    assert [t.step for t in off] in ([800], [])  # reached at the step after the last one run
    ref = RampGenerator(tuple(drive.program))
    assert ref.reference(400 * dt)[1] == pytest.approx(30.0)
    assert ref.reference(800 * dt)[1] == pytest.approx(0.0, abs=1e-9)
    drive.step(plant.measure())
    assert drive.state is DriveState.SWITCH_ON_DISABLED


def test_re_enable_holds_at_the_measured_position(mpc_config: FirmwareConfig) -> None:
    dt = mpc_config.t_s
    drive = _drive(mpc_config)
    plant = TestPlant(mpc_config.motor, dt, seed=4)
    drive.command(_cmd(DriveCommand.ENABLE, 0))
    drive.submit(PositionMoveCommand(start_step=0, theta_target=0.3, omega_max=40.0,
                                     alpha=3000.0))
    drive.command(_cmd(DriveCommand.DISABLE, 200))
    drive.command(_cmd(DriveCommand.ENABLE, 300))
    _run(drive, plant, 301)
    theta_meas = drive.firmware.log.theta_hat
    ref = RampGenerator(tuple(drive.program))
    theta_ref, omega_ref, _ = ref.reference(300 * dt)
    assert omega_ref == 0.0
    # the hold is the encoder reading at the enable step (one count = 9.6e-5 rad)
    assert abs(theta_ref - theta_meas) < 2 * 2 * math.pi / 65536
    assert 0.0 < theta_ref < 0.3


def test_a_late_move_starts_at_once_and_is_counted(mpc_config: FirmwareConfig) -> None:
    drive = _drive(mpc_config)
    meas = Measurement(0, 0, 0, 0)
    drive.command(_cmd(DriveCommand.ENABLE))
    for _ in range(10):
        drive.step(meas)
    drive.submit(VelocityMove(start_step=3, omega_target=10.0, alpha=1000.0))
    assert drive.late_moves == 1
    assert drive.moves[-1].start_step == 10


@given(theta0=st.floats(-5, 5), omega0=st.floats(-80, 80), target=st.floats(-5, 5),
       omega_max=st.floats(5, 200), alpha=st.floats(100, 10000))
def test_a_position_move_ends_on_target_within_its_limits(
        theta0: float, omega0: float, target: float, omega_max: float, alpha: float) -> None:
    move = PositionMove(start=0.0, theta_target=target, omega_max=omega_max, alpha=alpha)
    segs = position_segments(0.0, theta0, omega0, move)
    assert segs[-1][1:] == (target, 0.0, 0.0)
    times = [s[0] for s in segs]
    assert times == sorted(times)
    gen = RampGenerator([move], theta0=theta0, omega0=omega0)
    t_end = segs[-1][0]
    # continuity of position and speed at every segment boundary (closed form)
    for (t0, th0, w0, a0), (t1, th1, w1, _a1) in itertools.pairwise(segs):
        d = t1 - t0
        scale = 1.0 + abs(th1) + abs(w0) * d
        assert th0 + w0 * d + 0.5 * a0 * d * d == pytest.approx(th1, abs=1e-9 * scale)
        assert w0 + a0 * d == pytest.approx(w1, abs=1e-9 * (1 + abs(w1)))
    # the speed limit holds once the move has brought an initial overspeed down
    for i in range(1, 200):
        t = t_end * i / 200
        _th, w, a = gen.reference(t)
        assert abs(a) <= alpha * (1 + 1e-12)
        if abs(omega0) <= omega_max:
            assert abs(w) <= omega_max * (1 + 1e-9) + 1e-9
    assert gen.reference(t_end + 1.0)[:2] == (target, 0.0)
