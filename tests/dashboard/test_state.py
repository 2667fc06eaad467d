"""DashboardState: real encoded frames in, snapshot values, ages and statistics out."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import can
import pytest

from hil.dashboard.snapshot import CommandKind
from hil.dashboard.state import DashboardState
from hil.link.frames import BenchCommand, Fault, NodeRole, NodeState
from hil.link.wire import BitTiming, frame_time

from .conftest import ManualClock, Source

if TYPE_CHECKING:
    from hil.link.codec import Codec


def test_phase_currents_from_adc_codes(source: Source, state: DashboardState) -> None:
    source.measurement(5, i_a_code=100, i_b_code=-36)
    s = state.snapshot()
    assert s.i_a.value == pytest.approx(100 / 32)
    assert s.i_b.value == pytest.approx(-36 / 32)
    assert s.i_c.value == pytest.approx(-(100 - 36) / 32)
    assert s.i_a.age == 0.0
    assert not s.i_a.stale


def test_never_received_is_missing_not_zero(state: DashboardState) -> None:
    s = state.snapshot()
    for r in (s.theta, s.omega, s.i_d, s.t_load_hat, s.compute_us):
        assert not r.seen
        assert math.isnan(r.value)
        assert r.stale
    assert s.command_kind is CommandKind.NONE
    assert s.nodes == ()
    assert s.latency.count == 0


def test_values_go_stale_after_stale_after(source: Source, state: DashboardState,
                                          clock: ManualClock) -> None:
    source.truth(1, theta=1.0, omega=10.0, t_load=0.1, i_d=0.0, i_q=1.0)
    clock.advance(0.9)
    assert not state.snapshot().omega.stale
    clock.advance(0.2)
    s = state.snapshot()
    assert s.omega.stale
    assert s.omega.age == pytest.approx(1.1)
    assert s.omega.value == pytest.approx(10.0)


def test_tracking_errors_pair_truth_and_telemetry_by_counter(
        source: Source, state: DashboardState, clock: ManualClock) -> None:
    # step 40: truth and telemetry for the same measurement; step 80's truth arrives
    # before step 80's telemetry: the error must not mix step 80's truth with step 40's
    # reference
    source.truth(40, theta=2.0, omega=100.0, t_load=0.4, i_d=0.1, i_q=5.0)
    source.telemetry(40, theta_ref=2.001, omega_ref=100.5, t_load_hat=0.35)
    s = state.snapshot()
    assert s.tracking_paired
    assert s.theta_error.value == pytest.approx(1e-3, abs=1e-6)  # float32 on the wire
    assert s.omega_error.value == pytest.approx(0.5, abs=1 / 64)
    assert s.t_load_error.value == pytest.approx(-0.05, abs=2 / 1024)
    clock.advance(0.01)
    source.truth(80, theta=2.2, omega=101.0, t_load=0.4, i_d=0.1, i_q=5.0)
    assert state.snapshot().theta_error.value == pytest.approx(1e-3, abs=1e-6)
    source.telemetry(80, theta_ref=2.2003, omega_ref=101.0, t_load_hat=0.4)
    s = state.snapshot()
    assert s.theta_error.value == pytest.approx(3e-4, abs=1e-6)
    assert s.theta.value == pytest.approx(2.2, abs=1e-6)
    assert s.theta_ref.value == pytest.approx(2.2003, abs=1e-6)
    assert s.omega_ref.value == pytest.approx(101.0)


def test_unpaired_streams_fall_back_to_latest_values(
        source: Source, state: DashboardState, clock: ManualClock) -> None:
    source.truth(10, theta=1.0, omega=50.0, t_load=0.0, i_d=0.0, i_q=0.0)
    clock.advance(1.5)  # longer than stale_after without a pair
    source.telemetry(11, theta_ref=1.25, omega_ref=50.0, t_load_hat=0.0)
    s = state.snapshot()
    assert not s.tracking_paired
    assert s.theta_error.value == pytest.approx(0.25, abs=1e-6)


def test_latency_by_echoed_counter_and_period(source: Source, state: DashboardState) -> None:
    latencies = [200e-6, 300e-6, 400e-6, 250e-6, 5e-3]
    for k, lat in enumerate(latencies):
        ts = 10.0 + k * 1e-3
        source.measurement(k, ts=ts)
        source.gate(k, 0, ts=ts + lat)
    source.gate(200, 0, ts=11.0)  # echoes a measurement never seen: no latency sample
    s = state.snapshot()
    assert s.latency.count == len(latencies)
    assert s.latency.p50 == pytest.approx(300e-6)
    assert s.latency.max == pytest.approx(5e-3)
    assert s.latency.min == pytest.approx(200e-6)
    assert s.period.count == len(latencies) - 1
    assert s.period.p50 == pytest.approx(1e-3)
    assert s.period.std == pytest.approx(0.0, abs=1e-9)


def test_one_latency_sample_per_measurement(source: Source, state: DashboardState) -> None:
    source.measurement(3, ts=1.0)
    source.gate(3, 1, ts=1.0002)
    source.gate(3, 1, ts=1.0009)  # a second command for the same measurement
    assert state.snapshot().latency.count == 1


def test_switching_counts_leg_commutations(source: Source, state: DashboardState,
                                          clock: ManualClock) -> None:
    # 0 -> 4 -> 6 -> 7 -> 0 -> 7: 1 + 1 + 1 + 3 + 3 = 9 commutations over 5 transitions
    for k, v in enumerate((0, 4, 6, 7, 0, 7)):
        source.gate(k, v)
        clock.advance(0.01)
    clock.advance(-0.01)
    s = state.snapshot()
    assert s.command_kind is CommandKind.GATE
    assert s.vector == 7
    assert s.commutations_per_period == pytest.approx(9 / 5)
    assert s.switching_rate_hz == pytest.approx(9 / 0.05)
    # per-leg switching frequency in simulated time, as metrics.json defines it
    assert s.switching_frequency_hz == pytest.approx((9 / 5) / (6 * 25e-6))


def test_pwm_commands_show_duties_not_a_vector(source: Source, state: DashboardState) -> None:
    source.measurement(1)
    source.pwm(1, (0, 2048, 4095))
    s = state.snapshot()
    assert s.command_kind is CommandKind.PWM
    assert s.vector is None
    assert s.duties == pytest.approx((0.0, 2048 / 4095, 1.0))
    assert math.isnan(s.switching_rate_hz)


def test_compute_time_window(source: Source, state: DashboardState) -> None:
    for k, us in enumerate((10.0, 20.0, 30.0, 40.0, 50.0)):
        source.telemetry(k, theta_ref=0.0, omega_ref=0.0, t_load_hat=0.0, compute_us=us)
    s = state.snapshot()
    assert s.compute_us.value == pytest.approx(50.0)
    assert s.compute.p50 == pytest.approx(30.0)
    assert s.compute.max == pytest.approx(50.0)
    assert s.cost.value == pytest.approx(0.25)


def test_losses_duplicates_corrupt_and_foreign_frames(
        codec: Codec, source: Source, state: DashboardState) -> None:
    source.measurement(0)
    source.measurement(1)
    source.measurement(1)  # duplicate
    source.measurement(4)  # 2 and 3 lost
    fid, data = codec.encode_measurement(codec_measurement(5))
    bad = bytes([data[0] ^ 0xFF]) + data[1:]
    source.feed((fid, bad))  # CRC mismatch
    state.feed(can.Message(arbitration_id=0x7FF, data=b"\x01", is_extended_id=False))
    s = state.snapshot()
    assert s.link.duplicate == 1
    assert s.link.lost == 2
    assert s.link.corrupt == 1
    assert s.link.unknown_id == 1
    assert s.i_a.seen
    assert {r.name for r in s.frames} == {"Measurement", "?"}


def codec_measurement(counter: int):  # type: ignore[no-untyped-def]
    from firmware_model.signals import Measurement

    return Measurement(counter, 1, 2, 3)


def test_frame_rates_and_bus_load_with_a_bit_rate(codec: Codec, clock: ManualClock) -> None:
    timing = BitTiming(bitrate=1_000_000)
    state = DashboardState(codec, clock=clock, timing=timing)
    source = Source(codec, state, clock)
    for k in range(2001):  # 1 kHz of measurements for 2 s
        source.measurement(k)
        clock.advance(1e-3)
    clock.advance(-1e-3)
    s = state.snapshot()
    (row,) = s.frames
    assert row.name == "Measurement"
    assert row.count == 2001
    assert row.rate_hz == pytest.approx(1000.0, rel=2e-3)
    wire = frame_time(8, timing)
    assert s.bus_load == pytest.approx(1000 * wire.worst, rel=2e-3)
    assert s.bus_load_best == pytest.approx(1000 * wire.best, rel=2e-3)
    assert s.bus_description == "classic CAN 1 Mbit/s"


def test_virtual_bus_has_no_load(source: Source, state: DashboardState) -> None:
    source.measurement(0)
    s = state.snapshot()
    assert s.bus_load is None
    assert s.bus_description == "n/a (virtual)"
    assert s.frames[0].load is None


def test_rate_of_a_stopped_stream_decays_to_zero(source: Source, state: DashboardState,
                                                clock: ManualClock) -> None:
    source.run(1500)
    assert state.snapshot().frames[0].rate_hz == pytest.approx(1000.0, rel=0.01)
    clock.advance(2.0)
    s = state.snapshot()
    assert all(r.rate_hz == 0.0 and r.stale for r in s.frames)


def test_heartbeats_faults_and_dbc_mismatch(source: Source, state: DashboardState,
                                           clock: ManualClock) -> None:
    source.heartbeat(NodeRole.PLANT, NodeState.SAFE_STATE, 0, faults=Fault.NO_COMMAND,
                     uptime=12.5)
    source.heartbeat(NodeRole.FIRMWARE, NodeState.RUNNING, 0, dbc_hash=0x1234)
    clock.advance(0.5)
    s = state.snapshot()
    plant, firmware = s.nodes
    assert plant.role is NodeRole.PLANT
    assert plant.state is NodeState.SAFE_STATE
    assert plant.fault_names == ("NO_COMMAND",)
    assert plant.uptime == 12.0  # whole seconds on the wire (Uptime, 1 s)
    assert plant.age == pytest.approx(0.5)
    assert plant.dbc_ok
    assert firmware.fault_names == ()
    assert source.codec.layout_hash & 0xFFFF != 0x1234
    assert not firmware.dbc_ok


def test_reset_stats_keeps_values_and_zeroes_counters(
        source: Source, state: DashboardState) -> None:
    source.run(300, start=0)
    source.measurement(10)  # a jump back: out of order
    before = state.snapshot()
    assert before.latency.count > 0
    assert before.link.accepted > 0
    state.reset_stats()
    s = state.snapshot()
    assert s.link.accepted == 0
    assert s.link.out_of_order == 0
    assert s.latency.count == 0
    assert s.period.count == 0
    assert s.frames == ()
    assert s.theta.value == before.theta.value
    assert [n.role for n in s.nodes] == [n.role for n in before.nodes] != []


def test_trends_sample_at_most_once_per_trend_period(
        codec: Codec, clock: ManualClock) -> None:
    state = DashboardState(codec, clock=clock, trend_period=0.1, trend_points=5)
    source = Source(codec, state, clock)
    for k in range(100):  # 1 s of truth at 100 Hz
        source.truth(k, theta=0.0, omega=float(k), t_load=0.0, i_d=0.0, i_q=0.0)
        clock.advance(0.01)
    trend = state.snapshot().trends["omega"]
    assert len(trend) == 5
    assert list(trend) == sorted(trend)
    assert trend[-1] >= 90.0


def test_a_new_run_is_not_counted_as_lost_frames(source: Source, state: DashboardState,
                                                clock: ManualClock) -> None:
    source.run(300)  # counters end at 299 % 256 = 43
    source.control(BenchCommand.STOP)
    source.run(300)  # restarts at 0: a new run after STOP
    clock.advance(3.0)  # silence longer than resync_after, then a restarted node
    source.run(200, start=0)
    s = state.snapshot()
    assert s.link.lost == 0
    assert s.link.out_of_order == 0
    assert s.link.duplicate == 0
    assert s.control == "STOP"
    source.measurement(202)  # a real gap (within e2e_max_delta_counter) is still a loss
    assert state.snapshot().link.lost == 2


def test_command_after_the_next_measurement_is_late(source: Source,
                                                   state: DashboardState) -> None:
    source.measurement(0, ts=1.000)
    source.gate(0, 1, ts=1.0002)  # in time
    source.measurement(1, ts=1.001)
    source.measurement(2, ts=1.002)
    source.gate(1, 1, ts=1.0021)  # measurement 2 already on the bus: missed its tick
    source.gate(2, 1, ts=1.0022)
    s = state.snapshot()
    assert s.commands_answered == 3
    assert s.commands_late == 1
