"""Motion frames (cmd 4-7): drive commands and two-frame moves, E2E-protected, in the DBC."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_model.drive import (
    IMMEDIATE,
    DriveCommand,
    DriveState,
    PositionMoveCommand,
    StateCommand,
    VelocityMove,
)
from hil.link.codec import Codec
from hil.link.errors import CrcError
from hil.link.frames import Heartbeat, NodeRole, NodeState
from hil.link.motion import MoveAssembler, MoveRangeError
from hil.link.receiver import FrameReceiver

COUNT = 2 * math.pi / 65536


def test_ids_follow_the_node_id_convention() -> None:
    for node in (1, 5):
        codec = Codec(node_id=node)
        for cmd, name in enumerate(("DriveControl", "MoveStart", "MoveVelocity",
                                    "MovePosition"), start=4):
            assert codec.frame_ids[name] == node << 5 | cmd
        assert codec.lengths["MoveVelocity"] == 5
        assert all(codec.lengths[n] == 8 for n in ("DriveControl", "MoveStart",
                                                   "MovePosition"))


def test_a_position_move_round_trips_through_two_frames() -> None:
    codec = Codec()
    move = PositionMoveCommand(start_step=123_456, theta_target=-12.5, omega_max=60.0,
                               alpha=3000.0)
    frames = codec.motion.encode_move(move)
    asm = MoveAssembler()
    out = [asm.feed(codec.decode(fid, data).payload) for fid, data in frames]
    assert out[0] is None
    got = out[1]
    assert isinstance(got, PositionMoveCommand)
    assert got == codec.motion.quantise(move)
    assert got.start_step == 123_456
    assert abs(got.theta_target - move.theta_target) <= COUNT / 2  # one encoder count
    assert (got.omega_max, got.alpha) == (60.0, 3000.0)


@given(step=st.integers(0, 2**32 - 2), omega=st.floats(-8000, 8000),
       alpha=st.integers(1, 65535))
def test_velocity_moves_round_trip_within_half_an_lsb(step: int, omega: float,
                                                      alpha: int) -> None:
    codec = Codec()
    move = VelocityMove(start_step=step, omega_target=omega, alpha=float(alpha))
    asm = MoveAssembler()
    got = [asm.feed(codec.decode(fid, data).payload)
           for fid, data in codec.motion.encode_move(move)][-1]
    assert isinstance(got, VelocityMove)
    assert got.start_step == step
    assert abs(got.omega_target - omega) <= 2.0**-10 / 2
    assert got.alpha == alpha
    assert got == codec.motion.quantise(move)  # offline executes exactly what arrives


def test_state_commands_and_immediate() -> None:
    codec = Codec()
    for command in DriveCommand:
        for step in (0, 77, IMMEDIATE):
            fid, data = codec.motion.encode_state_command(
                StateCommand(command=command, start_step=step))
            frame = codec.decode(fid, data)
            assert frame.name == "DriveControl"
            assert frame.payload == StateCommand(command=command, start_step=step)


def test_corrupt_and_unpaired_frames_are_dropped_and_counted() -> None:
    codec = Codec()
    rx = FrameReceiver(codec)
    (_f1, _d1), (f2, d2) = codec.motion.encode_move(
        VelocityMove(start_step=5, omega_target=1.0, alpha=10.0))
    bad = bytes([d2[0] ^ 0x01]) + d2[1:]
    with pytest.raises(CrcError):
        codec.decode(f2, bad)
    assert rx.handle(f2, bad, 0.0) is None
    assert rx.stats.crc_errors == 1
    asm = MoveAssembler()
    # a second frame without its MoveStart, or with another MoveId, completes nothing
    assert asm.feed(codec.decode(f2, d2).payload) is None
    (g1, e1), (_g2, _e2) = codec.motion.encode_move(
        VelocityMove(start_step=6, omega_target=1.0, alpha=10.0))
    asm.feed(codec.decode(g1, e1).payload)
    assert asm.feed(codec.decode(f2, d2).payload) is None
    assert asm.mismatched == 2


def test_values_beyond_the_dbc_are_refused() -> None:
    codec = Codec()
    with pytest.raises(MoveRangeError, match="alpha"):
        codec.motion.quantise(VelocityMove(start_step=0, omega_target=1.0, alpha=1e6))
    with pytest.raises(MoveRangeError, match="omega_max"):
        codec.motion.quantise(PositionMoveCommand(start_step=0, theta_target=1.0,
                                                  omega_max=2000.0, alpha=100.0))


def test_the_firmware_heartbeat_carries_the_drive_state() -> None:
    codec = Codec()
    for state in DriveState:
        hb = Heartbeat(role=NodeRole.FIRMWARE, state=NodeState.RUNNING,
                       dbc_hash=codec.layout_hash & 0xFFFF, drive_state=state, uptime=12.34)
        got = codec.decode(*codec.encode_heartbeat(hb)).payload
        assert isinstance(got, Heartbeat)
        assert got.drive_state is state
        assert got.uptime == 12.0  # whole seconds, 8 bits beside the drive state
    firmware = Heartbeat(role=NodeRole.FIRMWARE, state=NodeState.RUNNING,
                         dbc_hash=codec.layout_hash & 0xFFFF, uptime=300.0,
                         drive_state=DriveState.FAULT)
    got = codec.decode(*codec.encode_heartbeat(firmware)).payload
    assert isinstance(got, Heartbeat)
    assert (got.uptime, got.drive_state) == (300.0 - 256.0, DriveState.FAULT)  # wraps at 256 s
    plant = Heartbeat(role=NodeRole.PLANT, state=NodeState.RUNNING,
                      dbc_hash=codec.layout_hash & 0xFFFF, uptime=300.0)
    got = codec.decode(*codec.encode_heartbeat(plant)).payload
    assert isinstance(got, Heartbeat)
    assert got.drive_state is None
    assert got.uptime == 300.0  # the plant keeps its 11-bit uptime (2048 s)


@pytest.mark.parametrize("min_ok", [1, 2, 5])
@pytest.mark.parametrize("last", [0, 5, 100, 128, 129, 200, 255])
def test_a_new_sender_syncs_the_receivers_counters(last: int, min_ok: int) -> None:
    """Whatever counter the drive accepted last, a fresh sender's command gets through
    (``min_ok`` = the drive's ``[link] e2e_min_ok_to_valid``)."""
    codec = Codec()
    rx = FrameReceiver(codec, min_ok=min_ok)
    old = Codec()  # the previous sender: its last frames set the receiver's counters
    old.set_counter("DriveControl", last)
    old.set_counter("MoveStart", last % 16)
    old.set_counter("MovePosition", last % 16)
    rx.handle(*old.motion.encode_state_command(StateCommand(command=DriveCommand.NOP)), 0.0)
    for fid, data in old.motion.encode_move(PositionMoveCommand(
            start_step=1, theta_target=0.1, omega_max=1.0, alpha=1.0)):
        rx.handle(fid, data, 0.0)
    for first in (0, 77, 200, last, (last - 1) % 256, (last + 3) % 256, (last + 9) % 256):
        new = Codec()
        for fid, data in new.motion.sync_frames(first, min_ok):
            rx.handle(fid, data, 0.0)
        got = rx.handle(*new.motion.encode_state_command(
            StateCommand(command=DriveCommand.ENABLE)), 0.0)
        assert got is not None
        assert got.payload == StateCommand(command=DriveCommand.ENABLE)
        asm = MoveAssembler()
        move = PositionMoveCommand(start_step=IMMEDIATE, theta_target=1.0, omega_max=10.0,
                                   alpha=100.0)
        decoded = [rx.handle(fid, data, 0.0) for fid, data in new.motion.encode_move(move)]
        assert all(d is not None for d in decoded)
        assert [asm.feed(d.payload) for d in decoded if d is not None][-1] == \
            new.motion.quantise(move)
