"""Hypothesis round trips over every signal's range: raw integer codes exact, scaled
values within scale/2 (saturating at the range ends)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_model.signals import DUTY_CODE_MAX, GateCommand, Measurement, PwmCommand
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

CODEC = Codec()
u8 = st.integers(0, 255)
adc = st.integers(-2048, 2047)
duty = st.integers(0, DUTY_CODE_MAX)
node_ids = st.integers(0, 63)

pytestmark = pytest.mark.timeout(120)


@given(u8, adc, adc, st.integers(0, 0xFFFF), node_ids)
def test_measurement_roundtrip_is_exact(c: int, a: int, b: int, enc: int, node: int) -> None:
    codec = CODEC if node == 1 else Codec(node_id=node)
    m = Measurement(c, a, b, enc)
    frame_id, data = codec.encode_measurement(m)
    assert frame_id == node << 5 | 0x01
    assert len(data) == 8
    decoded = codec.decode(frame_id, data, 0.0)
    assert decoded.payload == m
    assert decoded.counter == c
    assert decoded.node_id == node


@given(u8, st.integers(0, 7), u8, st.booleans())
def test_gate_roundtrip_is_exact(echo: int, vector: int, seq: int, enable: bool) -> None:
    frame_id, data = CODEC.encode_command(GateCommand(echo, vector, enable), counter=seq)
    d = CODEC.decode(frame_id, data, 0.0)
    assert d.payload == GateCommand(echo, vector, enable)
    assert d.counter == seq
    assert data[4] == vector | (8 if enable else 0)


@given(u8, duty, duty, duty, st.integers(0, 15), st.booleans())
def test_pwm_roundtrip_is_exact(  # noqa: PLR0917
    echo: int, a: int, b: int, c: int, seq: int, enable: bool
) -> None:
    frame_id, data = CODEC.encode_command(PwmCommand(echo, a, b, c, enable), counter=seq)
    d = CODEC.decode(frame_id, data, 0.0)
    assert d.payload == PwmCommand(echo, a, b, c, enable)
    assert d.counter == seq


@given(st.sampled_from(BenchCommand), st.sampled_from(RunMode), st.integers(0, 2**32 - 1), u8)
def test_control_roundtrip(cmd: BenchCommand, mode: RunMode, seed: int, seq: int) -> None:
    ctrl = BenchControl(command=cmd, mode=mode, seed=seed)
    d = CODEC.decode(*CODEC.encode_control(ctrl, counter=seq), 0.0)
    assert (d.payload, d.counter) == (ctrl, seq)


@given(
    role=st.sampled_from([NodeRole.PLANT, NodeRole.FIRMWARE]),
    state=st.sampled_from(NodeState),
    faults=st.integers(0, 255),
    dbc_hash=st.integers(0, 0xFFFF),
    counter=u8,
    uptime=st.floats(0.0, 1e6),
)
def test_heartbeat_roundtrip(
    *, role: NodeRole, state: NodeState, faults: int, dbc_hash: int, counter: int, uptime: float
) -> None:
    hb = Heartbeat(
        role=role,
        state=state,
        faults=Fault(faults),
        dbc_hash=dbc_hash,
        counter=counter,
        uptime=uptime,
    )
    got = CODEC.decode(*CODEC.encode_heartbeat(hb), 0.0).payload
    assert isinstance(got, Heartbeat)
    assert (got.role, got.state, got.faults, got.dbc_hash, got.counter) == (
        role,
        state,
        Fault(faults),
        dbc_hash,
        counter,
    )
    # whole seconds (the signal's scale, truncated), modulo the wrap: 11 bits (2048 s) for the
    # plant, 8 bits (256 s) for the firmware, whose heartbeat also carries the drive state
    wrap = 2048 if role is NodeRole.PLANT else 256
    assert got.uptime == float(int(uptime) % wrap)


def _within(got: float, want: float, scale: float, lo: float, hi: float) -> None:
    clipped = min(max(want, lo), hi)
    assert abs(got - clipped) <= scale / 2 + 1e-12


finite = st.floats(-1e4, 1e4, allow_nan=False)


@given(
    theta_ref=finite,
    theta_hat=finite,
    omega_ref=finite,
    omega_hat=finite,
    t_load_hat=finite,
    alpha=st.floats(-40000, 40000),
    compute=st.floats(0, 7000),
    meas=u8,
)
def test_telemetry_roundtrip_within_half_lsb(
    *,
    theta_ref: float,
    theta_hat: float,
    omega_ref: float,
    omega_hat: float,
    t_load_hat: float,
    alpha: float,
    compute: float,
    meas: int,
) -> None:
    t = FirmwareTelemetry(
        theta_ref=theta_ref,
        theta_hat=theta_hat,
        omega_ref=omega_ref,
        omega_hat=omega_hat,
        t_load_hat=t_load_hat,
        alpha_ref=alpha,
        cost=theta_ref * 3.0,
        compute_us=compute,
        meas_counter=meas,
        vector=meas % 8,
    )
    pos, spd, step = (CODEC.decode(i, d, 0.0).payload for i, d in CODEC.encode_telemetry(t))
    assert isinstance(pos, TelemetryPosition)
    assert isinstance(spd, TelemetrySpeed)
    assert isinstance(step, TelemetryStep)
    assert pos.theta_ref == pytest.approx(theta_ref, rel=2**-24)  # float32
    assert pos.theta_hat == pytest.approx(theta_hat, rel=2**-24)
    _within(spd.omega_ref, omega_ref, 1 / 64, -512, 32767 / 64)
    _within(spd.omega_hat, omega_hat, 1 / 64, -512, 32767 / 64)
    _within(spd.t_load_hat, t_load_hat, 1 / 1024, -32767 / 1024, 32767 / 1024)
    _within(spd.alpha_ref, alpha, 1.0, -32768, 32767)
    _within(step.compute_us, compute, 0.1, 0.0, 6553.5)
    assert (step.meas_counter, step.vector) == (meas, meas % 8)


@given(
    theta=finite,
    omega=finite,
    t_load=finite,
    i_d=st.floats(-200, 200),
    i_q=st.floats(-200, 200),
    meas=u8,
)
def test_truth_roundtrip_within_half_lsb(
    *, theta: float, omega: float, t_load: float, i_d: float, i_q: float, meas: int
) -> None:
    x = PlantTruth(theta=theta, omega=omega, t_load=t_load, i_d=i_d, i_q=i_q, meas_counter=meas)
    (pi, pd), (ci, cd) = CODEC.encode_truth(x)
    p = CODEC.decode(pi, pd, 0.0).payload
    c = CODEC.decode(ci, cd, 0.0).payload
    assert isinstance(p, TruthPosition)
    assert isinstance(c, TruthCurrent)
    assert p.theta == pytest.approx(theta, rel=2**-24)
    _within(p.omega, omega, 1 / 64, -512, 32767 / 64)
    _within(p.t_load, t_load, 1 / 1024, -32767 / 1024, 32767 / 1024)
    _within(c.i_d, i_d, 1 / 256, -128, 32767 / 256)
    _within(c.i_q, i_q, 1 / 256, -128, 32767 / 256)
    assert c.meas_counter == meas
    assert c.vector is None


def test_float_signals_keep_nan_and_inf() -> None:
    t = FirmwareTelemetry(
        theta_ref=math.inf, theta_hat=-math.inf, omega_ref=math.nan, omega_hat=0.0, cost=math.nan
    )
    pos, spd, step = (CODEC.decode(i, d, 0.0).payload for i, d in CODEC.encode_telemetry(t))
    assert isinstance(pos, TelemetryPosition)
    assert isinstance(spd, TelemetrySpeed)
    assert isinstance(step, TelemetryStep)
    assert (pos.theta_ref, pos.theta_hat) == (math.inf, -math.inf)
    assert spd.omega_ref == 0.0  # NaN in an integer signal encodes as 0
    assert math.isnan(step.cost)
