"""Golden bytes for every frame of dbc/hil_pmsm.dbc (cantools motohawk style).

The bytes were checked by hand against the layout in the DBC comments; the E2E CRCs are
also recomputed with cantools' own AUTOSAR helpers.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from cantools.autosar.end_to_end import compute_profile2_crc, compute_profile5_crc

from firmware_model.drive import DriveState
from firmware_model.signals import GateCommand, Measurement, PwmCommand
from hil.link.codec import Codec
from hil.link.frames import (
    BenchCommand,
    BenchControl,
    Fault,
    FirmwareTelemetry,
    Heartbeat,
    NodeRole,
    NodeState,
    PlantTruth,
    RunMode,
    TelemetryPosition,
    TelemetrySpeed,
    TelemetryStep,
    TruthCurrent,
    TruthPosition,
)


@pytest.fixture(scope="module")
def codec() -> Codec:
    return Codec()


MEAS = Measurement(0x5A, -2048, 2047, 0xBEEF)


def test_measurement_golden(codec: Codec) -> None:
    frame_id, data = codec.encode_measurement(MEAS)
    assert frame_id == 0x021
    assert data.hex() == "8a0f5a00f87fefbe"
    assert compute_profile5_crc(data, 0x021) == data[0] | data[1] << 8
    assert codec.decode(frame_id, data, 1.5).payload == MEAS
    assert codec.encode_measurement(Measurement(0, 0, 0, 0)) == (
        0x21,
        bytes.fromhex("e904") + bytes(6),
    )


def test_node_id_moves_the_identifier_and_the_data_id() -> None:
    frame_id, data = Codec(node_id=2).encode_measurement(MEAS)
    assert frame_id == 0x041
    assert data.hex() == "a0045a00f87fefbe"  # same signals, CRC over DataID 0x041
    assert compute_profile5_crc(data, 0x041) == data[0] | data[1] << 8


def test_gate_command_golden(codec: Codec) -> None:
    frame_id, data = codec.encode_command(GateCommand(0x5A, 6), counter=0x11)
    assert frame_id == 0x022
    # byte 4 = vector 4*S_a + 2*S_b + S_c (bits 32-34) + 8 * Enable (bit 35)
    assert data.hex() == "12d9115a0e"
    assert compute_profile5_crc(data, 0x022) == data[0] | data[1] << 8
    decoded = codec.decode(frame_id, data, 0.0)
    assert decoded.payload == GateCommand(0x5A, 6, True)
    assert decoded.counter == 0x11
    # enable = 0: the safe-state request, the switch bits still carried
    frame_id, data = codec.encode_command(GateCommand(0x5A, 6, enable=False), counter=0x11)
    assert data.hex() == "b370115a06"
    assert compute_profile5_crc(data, 0x022) == data[0] | data[1] << 8
    assert codec.decode(frame_id, data, 0.0).payload == GateCommand(0x5A, 6, enable=False)


def test_pwm_command_golden(codec: Codec) -> None:
    frame_id, data = codec.encode_command(PwmCommand(0x5A, 0, 2048, 4095), counter=9)
    assert frame_id == 0x023
    assert data.hex() == "ab195a000080ff0f"  # byte 1 = counter 9 (bits 8-11) + 16 * Enable (12)
    assert compute_profile2_crc(data, (0x023 + 9) % 256) == data[0]
    decoded = codec.decode(frame_id, data, 0.0)
    assert decoded.payload == PwmCommand(0x5A, 0, 2048, 4095)
    assert decoded.counter == 9
    frame_id, data = codec.encode_command(PwmCommand(0x5A, 0, 2048, 4095, enable=False),
                                          counter=9)
    assert data.hex() == "09095a000080ff0f"
    assert compute_profile2_crc(data, (0x023 + 9) % 256) == data[0]
    assert codec.decode(frame_id, data, 0.0).payload.enable is False  # type: ignore[union-attr]


def test_bench_control_golden(codec: Codec) -> None:
    ctrl = BenchControl(command=BenchCommand.RESET, mode=RunMode.REALTIME, seed=0x12345678)
    frame_id, data = codec.encode_control(ctrl, counter=3)
    assert (frame_id, data.hex()) == (0x020, "c52b031178563412")
    assert compute_profile5_crc(data, 0x020) == data[0] | data[1] << 8
    assert codec.decode(frame_id, data, 0.0).payload == ctrl


def test_heartbeat_golden(codec: Codec) -> None:
    hb = Heartbeat(
        role=NodeRole.FIRMWARE,
        state=NodeState.RUNNING,
        faults=Fault.NO_COMMAND | Fault.DBC_MISMATCH,
        dbc_hash=0xABCD,
        counter=200,
        uptime=12.34,
        drive_state=DriveState.OPERATION_ENABLED,
    )
    frame_id, data = codec.encode_heartbeat(hb)
    # CRC 0-1, counter 200 (byte 2), faults 0x42 (byte 3), DbcHash (4-5), byte 6 =
    # role 1 | state 3 << 2 | (uptime 12 & 7) << 5, byte 7 = uptime 12 >> 3 (whole seconds,
    # 5 bits) | DriveState 4 (OperationEnabled) << 5
    assert (frame_id, data.hex()[4:]) == (0x029, "c842cdab8d81")
    assert compute_profile5_crc(data, 0x029) == data[0] | data[1] << 8
    assert codec.decode(frame_id, data, 0.0).payload == replace(hb, uptime=12.0)
    plant = Heartbeat(
        role=NodeRole.PLANT, state=NodeState.IDLE, dbc_hash=0x048A, counter=1, uptime=0.5
    )
    frame_id, data = codec.encode_heartbeat(plant)
    assert (frame_id, data.hex()) == (0x028, "77e801008a040400")
    assert compute_profile5_crc(data, 0x028) == data[0] | data[1] << 8


def test_layout_hash_is_pinned(codec: Codec) -> None:
    # Changing any frame layout must change this (and the heartbeats then disagree).
    assert codec.layout_hash == 0xF6A5  # with the motion frames (cmd 4-7) and DriveState


def test_telemetry_golden(codec: Codec) -> None:
    t = FirmwareTelemetry(
        theta_ref=1.5,
        theta_hat=-2.25,
        omega_ref=200.0,
        omega_hat=-0.5,
        t_load_hat=0.4,
        alpha_ref=4500.0,
        cost=0.125,
        compute_us=26.7,
        meas_counter=0x5A,
        vector=5,
    )
    frames = codec.encode_telemetry(t)
    assert [(i, d.hex()) for i, d in frames] == [
        (0x030, "0000c03f000010c0"),
        (0x031, "0032e0ff9a019411"),
        (0x032, "0000003e0b015a05"),
    ]
    payloads = [codec.decode(i, d, 0.0).payload for i, d in frames]
    assert payloads[0] == TelemetryPosition(theta_ref=1.5, theta_hat=-2.25)
    assert payloads[1] == TelemetrySpeed(
        omega_ref=200.0, omega_hat=-0.5, t_load_hat=410 / 1024, alpha_ref=4500.0
    )
    step = payloads[2]
    assert isinstance(step, TelemetryStep)
    assert step.cost == 0.125
    assert step.compute_us == pytest.approx(26.7)
    assert (step.meas_counter, step.vector) == (0x5A, 5)


def test_telemetry_not_available_and_foc(codec: Codec) -> None:
    t = FirmwareTelemetry(theta_ref=0.0, theta_hat=0.0, omega_ref=0.0, omega_hat=0.0)
    _, speed, step = codec.encode_telemetry(t)
    assert speed[1].hex() == "0000000000800000"  # TLoadHat raw -32768 = NotAvailable
    s = codec.decode(*speed, 0.0).payload
    assert isinstance(s, TelemetrySpeed)
    assert math.isnan(s.t_load_hat)
    st = codec.decode(*step, 0.0).payload
    assert isinstance(st, TelemetryStep)
    assert math.isnan(st.cost)
    assert st.vector is None
    assert step[1][7] == 0x0F


def test_truth_golden(codec: Codec) -> None:
    x = PlantTruth(theta=31.25, omega=199.984375, t_load=0.2, i_d=-0.5, i_q=37.8, meas_counter=0x5A)
    (pid, pos), (cid, cur) = codec.encode_truth(x)
    assert (pid, pos.hex()) == (0x038, "0000fa41ff31cd00")
    assert (cid, cur.hex()) == (0x039, "80ffcd255a0f")
    assert codec.decode(pid, pos, 0.0).payload == TruthPosition(
        theta=31.25, omega=199.984375, t_load=205 / 1024
    )
    assert codec.decode(cid, cur, 0.0).payload == TruthCurrent(
        i_d=-0.5, i_q=9677 / 256, meas_counter=0x5A, vector=None
    )


def test_saturation(codec: Codec) -> None:
    x = PlantTruth(theta=0.0, omega=1e6, t_load=-1e6, i_d=math.inf, i_q=-math.inf)
    (pid, pos), (cid, cur) = codec.encode_truth(x)
    p = codec.decode(pid, pos, 0.0).payload
    c = codec.decode(cid, cur, 0.0).payload
    assert isinstance(p, TruthPosition)
    assert isinstance(c, TruthCurrent)
    assert p.omega == 32767 / 64
    assert p.t_load == -32767 / 1024
    assert (c.i_d, c.i_q) == (32767 / 256, -32768 / 256)


def test_transmit_counters_advance_and_wrap(codec: Codec) -> None:
    fresh = Codec()
    gate = [fresh.decode(*fresh.encode_command(GateCommand(0, 0)), 0.0).counter for _ in range(3)]
    assert gate == [0, 1, 2]
    pwm = [
        fresh.decode(*fresh.encode_command(PwmCommand(0, 1, 2, 3)), 0.0).counter for _ in range(17)
    ]
    assert pwm == [*range(16), 0]


@pytest.mark.parametrize(
    "bad",
    [
        Measurement(256, 0, 0, 0),
        Measurement(0, 2048, 0, 0),
        Measurement(0, 0, -2049, 0),
        Measurement(0, 0, 0, 65536),
    ],
)
def test_measurement_out_of_range_raises(codec: Codec, bad: Measurement) -> None:
    with pytest.raises(ValueError, match="out of range"):
        codec.encode_measurement(bad)


@pytest.mark.parametrize("bad", [GateCommand(0, 8), GateCommand(-1, 0), PwmCommand(0, 4096, 0, 0)])
def test_command_out_of_range_raises(codec: Codec, bad: GateCommand | PwmCommand) -> None:
    with pytest.raises(ValueError, match="out of range"):
        codec.encode_command(bad)
