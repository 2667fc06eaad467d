"""AUTOSAR E2E CRCs against cantools' helpers; bad frames are counted and ignored."""

from __future__ import annotations

import pytest
from cantools.autosar.end_to_end import compute_profile2_crc, compute_profile5_crc
from hypothesis import given
from hypothesis import strategies as st

from firmware_model.signals import GateCommand, Measurement, PwmCommand
from hil.link.codec import Codec
from hil.link.e2e import E2eProfile2, E2eProfile5
from hil.link.errors import CrcError, DlcError, FrameError, SignalValueError, UnknownIdError
from hil.link.frames import FirmwareTelemetry
from hil.link.receiver import FrameReceiver
from hil.link.sequence import SeqStatus, SequenceChecker

pytestmark = pytest.mark.timeout(60)
P5 = E2eProfile5(0x0321)
DATA_IDS = tuple((0x23 + c) % 256 for c in range(16))
P2 = E2eProfile2(DATA_IDS)


@given(st.binary(min_size=4, max_size=64))
def test_profile5_crc_equals_cantools(payload: bytes) -> None:
    assert P5.crc(payload) == compute_profile5_crc(payload, 0x0321)


@given(st.binary(min_size=2, max_size=64))
def test_profile2_crc_equals_cantools(payload: bytes) -> None:
    assert P2.crc(payload) == compute_profile2_crc(payload, DATA_IDS[payload[1] & 0x0F])


def test_crc_catches_every_single_bit_flip() -> None:
    codec = Codec()
    for frame_id, data in (
        codec.encode_measurement(Measurement(3, 100, -100, 4242)),
        codec.encode_command(GateCommand(3, 5)),
        codec.encode_command(PwmCommand(3, 1, 2, 4000)),
    ):
        for bit in range(8 * len(data)):
            bad = bytearray(data)
            bad[bit // 8] ^= 1 << (bit % 8)
            with pytest.raises(CrcError):
                codec.decode(frame_id, bytes(bad), 0.0)


def test_frame_of_another_node_fails_the_crc_of_ours() -> None:
    # Same cmd, other node: a different id. A frame re-labelled to our id fails the DataID.
    _, data = Codec(node_id=2).encode_measurement(Measurement(1, 0, 0, 0))
    with pytest.raises(CrcError):
        Codec(node_id=1).decode(0x021, data, 0.0)


@pytest.mark.parametrize(
    ("frame_id", "data", "error"),
    [
        (0x7FF, bytes(8), UnknownIdError),
        (0x041, bytes(8), UnknownIdError),  # node 2's measurement id
        (0x021, bytes(7), DlcError),
        (0x021, bytes(9), DlcError),
        (0x022, bytes(8), DlcError),
        (0x021, bytes(8), CrcError),
    ],
)
def test_decode_raises_frame_errors(frame_id: int, data: bytes, error: type[FrameError]) -> None:
    with pytest.raises(error) as info:
        Codec().decode(frame_id, data, 0.0)
    assert info.value.frame_id == frame_id
    assert info.value.exit_code == 3


def test_reserved_vector_code_is_a_value_error() -> None:
    codec = Codec()
    frame_id, data = codec.encode_telemetry(
        FirmwareTelemetry(theta_ref=0.0, theta_hat=0.0, omega_ref=0.0, omega_hat=0.0, vector=1)
    )[2]
    bad = bytearray(data)
    bad[7] = 0x09
    with pytest.raises(SignalValueError):
        codec.decode(frame_id, bytes(bad), 0.0)


def test_sequence_checker_classifies_and_wraps() -> None:
    s = SequenceChecker(256)
    got = [s.check(c) for c in (254, 255, 0, 0, 3, 2, 4)]
    assert got == [
        SeqStatus.FIRST,
        SeqStatus.OK,
        SeqStatus.OK,
        SeqStatus.DUPLICATE,
        SeqStatus.LOST,
        SeqStatus.OUT_OF_ORDER,
        SeqStatus.OK,
    ]
    assert s.last_gap == 0
    stats = s.stats
    assert (stats.accepted, stats.lost, stats.duplicate, stats.out_of_order) == (5, 2, 1, 1)


def test_sequence_checker_4_bit() -> None:
    s = SequenceChecker(16)
    assert [s.check(c).value for c in (14, 15, 0, 3, 2)] == [
        "first",
        "ok",
        "ok",
        "lost",
        "out_of_order",
    ]
    assert s.stats.lost == 2


def test_receiver_counts_and_ignores_bad_frames() -> None:
    codec = Codec()
    rx = FrameReceiver(codec)
    meas = [codec.encode_measurement(Measurement(c, c, -c, 10 * c)) for c in range(8)]
    fid = meas[0][0]
    script: list[tuple[int, bytes]] = [
        meas[0],
        meas[1],
        meas[1],  # duplicate
        meas[3],  # counter 2 skipped
        meas[2],  # late: out of order
        (fid, meas[4][1][:7]),  # wrong DLC
        (fid, bytes([meas[4][1][0] ^ 0xFF]) + meas[4][1][1:]),  # bad CRC
        (0x7FF, bytes(8)),  # unknown id
        (0x041, meas[4][1]),  # another node's id
        meas[4],
        meas[5],
    ]
    accepted = [rx.handle(i, d, float(k)) for k, (i, d) in enumerate(script)]
    counters = [f.payload.counter for f in accepted if f is not None]  # type: ignore[union-attr]
    assert counters == [0, 1, 3, 4, 5]
    s = rx.stats
    assert s.received == len(script)
    assert s.accepted == 5
    assert s.frames["Measurement"] == 5
    assert (s.duplicate, s.lost, s.out_of_order) == (1, 1, 1)
    assert (s.dlc_errors, s.crc_errors, s.unknown_id) == (1, 1, 2)
    assert s.corrupt == 2
    assert s.streams["Measurement"].corrupt == 2


def test_receiver_tracks_command_stream_separately() -> None:
    codec = Codec()
    rx = FrameReceiver(codec)
    for seq in (0, 1, 2, 5):
        assert rx.handle(*codec.encode_command(GateCommand(seq, 1), counter=seq), 0.0) is not None
    assert rx.stats.streams["GateCommand"].lost == 2
    assert rx.stats.streams["Measurement"].accepted == 0
    rx.resync()
    assert rx.handle(*codec.encode_command(GateCommand(0, 1), counter=0), 0.0) is not None
