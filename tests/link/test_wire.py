"""Wire time against hand-computed frame lengths (ISO 11898-1)."""

from __future__ import annotations

import math

import pytest

from hil.link.wire import (
    BitTiming,
    Traffic,
    bus_load,
    control_budget,
    fd_padded_length,
    frame_bits,
    frame_time,
)

pytestmark = pytest.mark.timeout(30)


@pytest.mark.parametrize(
    ("n", "best", "worst"),
    [
        # 47 + 8n fixed bits (SOF 1, id 11, RTR, IDE, r0, DLC 4, CRC 15, delim, ACK 2, EOF 7,
        # IFS 3); worst adds (34 + 8n - 1) // 4 stuff bits.
        (0, 47, 55),
        (3, 71, 85),
        (5, 87, 105),
        (8, 111, 135),
    ],
)
def test_classic_standard_frame_bits(n: int, best: int, worst: int) -> None:
    bits = frame_bits(n)
    assert (bits.best, bits.worst) == (best, worst)


def test_classic_extended_frame_bits() -> None:
    bits = frame_bits(8, extended=True)  # 67 + 64 = 131; + (54 + 64 - 1) // 4 = 29
    assert (bits.best, bits.worst) == (131, 160)


def test_classic_8_bytes_at_1_mbit_is_111_to_135_us() -> None:
    t = frame_time(8, BitTiming(bitrate=1_000_000))
    assert t.best == pytest.approx(111e-6)
    assert t.worst == pytest.approx(135e-6)
    t500 = frame_time(8, BitTiming(bitrate=500_000))
    assert t500.best == pytest.approx(222e-6)


def test_fd_frame_with_bit_rate_switch() -> None:
    # Nominal: SOF, 11 id, RRS, IDE, FDF, res, BRS (17) + CRC delim, ACK 2, EOF 7, IFS 3 (13).
    # Data phase: ESI, DLC 4, 64 data, stuff count 4, CRC 17, 6 fixed stuff bits = 96.
    timing = BitTiming(bitrate=1_000_000, fd=True, data_bitrate=5_000_000)
    t = frame_time(8, timing)
    assert (t.bits.fixed_nominal, t.bits.fixed_data) == (30, 96)
    assert t.best == pytest.approx(30e-6 + 96 * 0.2e-6)
    # dynamic stuffing over SOF..data (17 + 5 + 64 = 86 bits): (86 - 1) // 4 = 21, 4 of them
    # in the arbitration phase
    assert (t.bits.stuff_max_nominal, t.bits.stuff_max_data) == (4, 17)
    big = frame_bits(64, fd=True, brs=True)
    assert big.fixed_data == 1 + 4 + 512 + 4 + 21 + 7  # CRC-21 with 7 fixed stuff bits


def test_fd_without_brs_runs_at_nominal_rate() -> None:
    t = frame_time(8, BitTiming(bitrate=1_000_000, fd=True))
    assert t.bits.fixed_data == 0
    assert t.best == pytest.approx(126e-6)


def test_fd_lengths_pad() -> None:
    assert [fd_padded_length(n) for n in (0, 8, 9, 13, 17, 33, 64)] == [0, 8, 12, 16, 20, 48, 64]
    with pytest.raises(ValueError, match="64"):
        fd_padded_length(65)
    with pytest.raises(ValueError, match="8 bytes"):
        frame_bits(9)


def test_bit_timing_validation() -> None:
    with pytest.raises(ValueError, match="fd"):
        BitTiming(bitrate=500_000, data_bitrate=2_000_000)
    with pytest.raises(ValueError, match="below"):
        BitTiming(bitrate=1_000_000, fd=True, data_bitrate=500_000)


def test_bus_load_sums_streams() -> None:
    load = bus_load(
        [
            Traffic(name="a", payload_bytes=8, rate_hz=1000),
            Traffic(name="b", payload_bytes=0, rate_hz=2000),
        ],
        BitTiming(bitrate=1_000_000),
    )
    assert load.load_best == pytest.approx(111e-3 + 2 * 47e-3)
    assert load.load_worst == pytest.approx(135e-3 + 2 * 55e-3)


def test_control_budget_paper_round_trips() -> None:
    classic = control_budget(1e-3, BitTiming(bitrate=1_000_000), command_bytes=5)
    assert classic.round_trip_best == pytest.approx(198e-6)  # 111 + 87 bits
    assert classic.round_trip_worst == pytest.approx(240e-6)  # 135 + 105 bits
    assert classic.fits
    tight = control_budget(25e-6, BitTiming(bitrate=1_000_000), command_bytes=5)
    assert not tight.fits
    assert tight.min_period == pytest.approx(240e-6)
    fd = control_budget(1e-3, BitTiming(bitrate=1_000_000, fd=True, data_bitrate=5_000_000))
    assert 90e-6 < fd.round_trip_best < fd.round_trip_worst < 120e-6


def test_control_budget_with_a_full_background() -> None:
    bg = [Traffic(name="flood", payload_bytes=8, rate_hz=10_000)]  # 111..135 % of 1 Mbit/s
    b = control_budget(1e-3, BitTiming(bitrate=1_000_000), background=bg)
    assert not b.fits
    assert math.isinf(b.min_period)
