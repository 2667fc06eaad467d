"""Random, replayed and forged frames on every id against both nodes' receive paths.

A hypothesis state machine plays a shared bus: legitimate senders (plant: Measurement,
PlantHeartbeat; firmware: GateCommand, PwmCommand, FirmwareHeartbeat; bench:
BenchControl) send frames in sequence, sometimes with losses, while an attacker sends
random bytes, replays of earlier frames and forged frames with a valid CRC and any
counter, on every id (also unknown ones). Every frame goes to the firmware's and the
plant's :class:`~hil.link.receiver.FrameReceiver` (the real codec, the ``handle`` seam),
built with the ``[link]`` keys under test.

Checked after every frame:

* nothing raises; every frame is classified exactly once (received = accepted + unknown
  + corrupt + repeated + wrong sequence + synchronising), per stream and in total;
* the CRC and DLC error counts are exact: they equal the frames whose CRC or length is
  wrong by cantools' own AUTOSAR E2E helpers (an independent oracle);
* a frame with a bad CRC is never taken (a random heartbeat is counted, never believed);
* without attacker frames since the last reset, losses are counted exactly;
* recovery bound: after the last attacker frame, the legitimate stream is taken again
  (state VALID) by its ``e2e_min_ok_to_valid + 2``-th frame at the latest (the worst case:
  a forged frame became the reference; the legitimate frames open a candidate sequence,
  adopted at its ``min_ok + 1``-th frame, unless one of them repeats the forged counter,
  which is never taken, and the next then fits the reference).
"""

from __future__ import annotations

import pytest
from cantools.autosar.end_to_end import compute_profile2_crc, compute_profile5_crc
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from firmware_model.drive import DriveCommand, PositionMoveCommand, StateCommand, VelocityMove
from firmware_model.signals import GateCommand, Measurement, PwmCommand
from hil.link.codec import (
    BENCH_CONTROL,
    FIRMWARE_HEARTBEAT,
    GATE_COMMAND,
    MEASUREMENT,
    PLANT_HEARTBEAT,
    PWM_COMMAND,
    Codec,
)
from hil.link.frames import BenchCommand, BenchControl, Heartbeat, NodeRole, NodeState
from hil.link.motion import DRIVE_CONTROL, MOVE_POSITION, MOVE_START, MOVE_VELOCITY
from hil.link.receiver import COUNTER_MODULI, FrameReceiver
from hil.link.sequence import E2eState

pytestmark = pytest.mark.timeout(300)

CODEC = Codec()
STREAMS = (MEASUREMENT, GATE_COMMAND, PWM_COMMAND, BENCH_CONTROL, PLANT_HEARTBEAT,
           FIRMWARE_HEARTBEAT, DRIVE_CONTROL, MOVE_START, MOVE_VELOCITY, MOVE_POSITION)
P2 = {PWM_COMMAND, MOVE_START, MOVE_VELOCITY, MOVE_POSITION}
E2E = {**CODEC.e2e, **CODEC.motion.e2e}


def _legit(name: str, counter: int) -> bytes:
    """The legitimate sender's frame of ``name`` with E2E counter ``counter``."""
    c = CODEC
    if name == MEASUREMENT:
        return c.encode_measurement(Measurement(counter, 5, -7, 1000 + counter))[1]
    if name == GATE_COMMAND:
        return c.encode_command(GateCommand(counter, counter % 8), counter=counter)[1]
    if name == PWM_COMMAND:
        return c.encode_command(PwmCommand(counter & 0xFF, 100, 2048, 4000), counter=counter)[1]
    if name == BENCH_CONTROL:
        return c.encode_control(BenchControl(command=BenchCommand.NOP), counter=counter)[1]
    if name in (DRIVE_CONTROL, MOVE_START, MOVE_VELOCITY, MOVE_POSITION):
        c.set_counter(name, counter)
        if name == DRIVE_CONTROL:
            return c.motion.encode_state_command(StateCommand(command=DriveCommand.NOP))[1]
        if name == MOVE_POSITION:
            return c.motion.encode_move(PositionMoveCommand(
                start_step=counter, theta_target=1.0, omega_max=10.0, alpha=100.0))[1][1]
        pair = c.motion.encode_move(VelocityMove(start_step=counter, omega_target=5.0,
                                                 alpha=100.0))
        return pair[0][1] if name == MOVE_START else pair[1][1]
    role = NodeRole.PLANT if name == PLANT_HEARTBEAT else NodeRole.FIRMWARE
    return c.encode_heartbeat(Heartbeat(role=role, state=NodeState.RUNNING, counter=counter,
                                        dbc_hash=c.layout_hash & 0xFFFF))[1]


def _crc_ok(frame_id: int, data: bytes) -> bool:
    """Independent oracle: the E2E CRC by cantools' AUTOSAR helpers, and the DLC."""
    name = CODEC.names.get(frame_id)
    if name is None or len(data) != CODEC.lengths[name]:
        return False
    if name in P2:
        return compute_profile2_crc(data, (frame_id + (data[1] & 0x0F)) % 256) == data[0]
    return compute_profile5_crc(data, frame_id) == data[0] | data[1] << 8


def _forge(name: str, data: bytes) -> bytes:
    """``data`` with a valid CRC for ``name`` (an attacker who knows the DataID)."""
    return E2E[name].protect(data)


class BusUnderAttack(RuleBasedStateMachine):
    """Both nodes' receivers on one bus with legitimate senders and an attacker."""

    @initialize(max_delta=st.integers(1, 7), min_ok=st.integers(1, 4))
    def setup(self, max_delta: int, min_ok: int) -> None:
        self.max_delta, self.min_ok = max_delta, min_ok
        self.rx = {node: FrameReceiver(CODEC, max_delta=max_delta, min_ok=min_ok)
                   for node in ("firmware", "plant")}
        self.next = dict.fromkeys(STREAMS, 0)  # the legit senders' next counters
        self.sent: list[tuple[int, bytes]] = []  # everything seen on the bus
        self.offered = dict.fromkeys(STREAMS, 0)
        self.bad = dict.fromkeys(STREAMS, 0)
        self.unknown = 0
        self.bad_dlc = 0
        self.bad_crc = 0
        self.total = 0
        self.clean = dict.fromkeys(STREAMS, True)  # no attacker frame on it yet
        self.legit_lost = dict.fromkeys(STREAMS, 0)
        self.since_attack = dict.fromkeys(STREAMS, 0)  # legit frames since the last attack
        self.attacked = dict.fromkeys(STREAMS, False)

    # ----------------------------------------------------------------- the bus
    def _put(self, frame_id: int, data: bytes) -> list[object]:
        self.total += 1
        self.sent.append((frame_id, data))
        name = CODEC.names.get(frame_id)
        protected = name in STREAMS
        if name is None:
            self.unknown += 1
        elif len(data) != CODEC.lengths[name]:
            self.bad_dlc += 1
        elif protected and not _crc_ok(frame_id, data):
            self.bad_crc += 1
        if protected:
            assert name is not None
            self.offered[name] += 1
            if not _crc_ok(frame_id, data):
                self.bad[name] += 1
        got = [rx.handle(frame_id, data, float(self.total)) for rx in self.rx.values()]
        if name is None or (protected and not _crc_ok(frame_id, data)):
            assert got == [None, None]  # never believed
        return got

    # ----------------------------------------------------------------- senders
    @rule(name=st.sampled_from(STREAMS), lost=st.integers(0, 7))
    def legit(self, name: str, lost: int) -> None:
        mod = COUNTER_MODULI[name]
        lost = min(lost, self.max_delta - 1)  # gaps the receiver bridges by design
        counter = (self.next[name] + lost) % mod
        self.next[name] = (counter + 1) % mod
        if self.offered[name] and not self.attacked[name]:
            self.legit_lost[name] += lost
        got = self._put(CODEC.frame_ids[name], _legit(name, counter))
        self.since_attack[name] += 1
        if self.attacked[name] and self.since_attack[name] > self.min_ok + 1:
            # the recovery bound: taken again by the (min_ok + 2)-th legit frame
            assert all(g is not None for g in got), (name, self.since_attack[name])
            for rx in self.rx.values():
                assert rx.sequences[name].state is E2eState.VALID

    def _attacked(self, name: str | None) -> None:
        if name in STREAMS:
            assert name is not None
            self.attacked[name] = True
            self.clean[name] = False
            self.since_attack[name] = 0

    @rule(frame_id=st.integers(0, 0x7FF), data=st.binary(min_size=0, max_size=8))
    def random_frame(self, frame_id: int, data: bytes) -> None:
        self._put(frame_id, data)
        self._attacked(CODEC.names.get(frame_id))

    @rule(name=st.sampled_from(STREAMS), data=st.binary(min_size=8, max_size=8))
    def random_on_stream(self, name: str, data: bytes) -> None:
        fid = CODEC.frame_ids[name]
        self._put(fid, data[: CODEC.lengths[name]])
        self._attacked(name)

    @rule(index=st.integers(0, 10_000))
    def replay(self, index: int) -> None:
        if not self.sent:
            return
        fid, data = self.sent[index % len(self.sent)]
        self._put(fid, data)
        self._attacked(CODEC.names.get(fid))

    @rule(name=st.sampled_from(STREAMS), counter=st.integers(0, 255),
          data=st.binary(min_size=8, max_size=8))
    def forged(self, name: str, counter: int, data: bytes) -> None:
        """A valid-CRC frame with any counter and any content."""
        raw = bytearray(data[: CODEC.lengths[name]])
        if name in P2:
            raw[1] = (raw[1] & 0xF0) | (counter & 0x0F)
        else:
            raw[2] = counter
        self._put(CODEC.frame_ids[name], _forge(name, bytes(raw)))
        self._attacked(name)

    # -------------------------------------------------------------- invariants
    @invariant()
    def counters_are_exact(self) -> None:
        if not hasattr(self, "rx"):
            return
        for rx in self.rx.values():
            s = rx.stats
            assert s.received == self.total
            assert s.unknown_id == self.unknown
            assert (s.dlc_errors, s.crc_errors) == (self.bad_dlc, self.bad_crc)  # the oracle's
            classified = s.accepted + s.unknown_id + s.corrupt + s.duplicate + s.out_of_order
            assert classified + s.sync == s.received
            for name in STREAMS:
                seq = s.streams[name]
                # bad CRC or DLC by the oracle, plus values outside their range (a forged
                # BenchControl command 5, a heartbeat state 7)
                assert seq.corrupt >= self.bad[name]
                assert (seq.accepted + seq.corrupt + seq.duplicate + seq.out_of_order
                        + seq.sync) == self.offered[name]
                assert seq.accepted == s.frames[name]
                if self.clean[name]:
                    assert seq.lost == self.legit_lost[name]
                    assert seq.accepted == self.offered[name]  # nothing legit dropped


TestBusUnderAttack = BusUnderAttack.TestCase
TestBusUnderAttack.settings = settings(
    max_examples=300, stateful_step_count=60, deadline=None,
    suppress_health_check=[HealthCheck.too_slow])
