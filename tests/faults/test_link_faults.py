"""Link faults in lockstep: each kind injected at the sender, its effect in the true plant
states, the receiver's detection, and the lockstep run equal to its offline twin bit for bit.

Runs are 12 ms of the paper's start (480 MPC steps) with the fault from 4 ms to 6 ms; the
effect of a lost command shows within one control period (the plant holds the last vector).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from twins import assert_columns_equal

from hil.config import BenchConfig
from hil.faults.report import NOT_DETECTED, fault_section
from hil.faults.schedule import parse_cli_fault
from hil.link.codec import Codec
from hil.link.faults import node_injectors
from hil.link.frames import Heartbeat, NodeRole, NodeState
from hil.link.receiver import FrameReceiver
from hil.plant.params import MissedCommand
from hil.report.outputs import trace_arrays
from hil.runtime.offline import simulate

from .conftest import run_lockstep

FOC = Path(__file__).resolve().parents[2] / "bench_configs" / "paper_foc.toml"
TRUE_STATES = ("theta", "omega", "i_d", "i_q")
T_S = 25e-6

# (kind, target, parameters, what the drive does about it)
CASES = [
    ("drop", "measurement", "every=5", "held"),
    ("drop", "command", "rate=0.2", "held"),
    ("delay", "command", "periods=3", "late"),
    ("duplicate", "measurement", "every=3", "none"),
    ("duplicate", "command", "every=2", "none"),
    ("reorder", "command", "every=4", "held"),
    ("corrupt_crc", "measurement", "every=4", "held"),
    ("stale_counter", "command", "every=4", "held"),
    ("replay", "measurement", "every=4,age=10", "none"),
    ("silence", "measurement", "", "held"),
]


def _config(short_path, fault: str) -> BenchConfig:
    config = BenchConfig.from_toml(short_path())
    return config.with_faults([parse_cli_fault(fault)])


def _first_injected_step(report: dict) -> int:
    return round(report["injected_at_s"] / T_S)


@pytest.mark.timeout(300)
@pytest.mark.parametrize(("kind", "target", "params", "effect"), CASES,
                         ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_link_fault_in_lockstep(short_path, kind: str, target: str, params: str,
                                effect: str) -> None:
    args = f"target={target}" + (f",{params}" if params else "")
    # silence: 3 measurements (70 us), a gap the firmware's receiver bridges (at most
    # e2e_max_delta_counter = 4 periods): survived, held vectors. A longer one is never
    # bridged in lockstep (no frame may move the firmware's clock, and its clock does not
    # run while no measurement comes): test_a_long_measurement_silence_in_lockstep_...
    window = "0.00007" if kind == "silence" else "0.002"
    config = _config(short_path, f"{kind}@0.004+{window}:{args}")
    clean = dataclasses.replace(config, faults=dataclasses.replace(config.faults, entries=()))
    ref = simulate(clean)
    ref_trace = trace_arrays(clean, ref.plant, ref.firmware)

    twin = simulate(config)
    twin_trace = trace_arrays(config, twin.plant, twin.firmware)
    run = run_lockstep(config)

    # lockstep equals its offline twin bit for bit, frames and all
    assert sorted(run.trace) == sorted(twin_trace)
    assert_columns_equal(run.trace, twin_trace)
    end = config.steps * T_S
    offline_report = fault_section(config.faults, twin.link_faults or {}, run_end_s=end,
                                   period_s=T_S)
    nodes = {"plant": run.plant.faults_json(), "firmware": run.firmware.faults_json()}
    lockstep_report = fault_section(config.faults, nodes, run_end_s=end, period_s=T_S)
    assert lockstep_report == offline_report
    report = offline_report[0]
    assert report["frames_affected"] > 0
    k0 = _first_injected_step(report)
    assert 0.004 <= report["injected_at_s"] < 0.006

    # nothing changes before the fault: the true states equal the fault-free run
    for key in TRUE_STATES:
        assert np.array_equal(twin_trace[key][: k0 + 1], ref_trace[key][: k0 + 1]), key
    diff = np.flatnonzero(twin_trace["vector"] != ref_trace["vector"])
    if effect == "none":
        # the receiver rejects the extra frame; control and physics are untouched
        for key in TRUE_STATES:
            assert np.array_equal(twin_trace[key], ref_trace[key]), key
        assert report["detected_by"].endswith("rejected")
        return
    # the fault changes the applied vectors from its first frame on, and so the true states
    assert diff.size > 0
    assert diff[0] >= k0
    assert not np.array_equal(twin_trace["i_q"], ref_trace["i_q"])
    if effect == "held":
        # every step whose command the fault took away: the plant applied what
        # [safety] missed_command says (zero: vector 000; hold: the vector of the step before)
        nodes_off = twin.link_faults or {}
        hit = [k for node in nodes_off.values() for e in node["entries"] for k in e["steps"]]
        assert hit
        zero = config.safety.missed_command is MissedCommand.ZERO
        for k in hit:
            expected = 0 if zero else twin_trace["vector"][k - 1]
            assert twin_trace["vector"][k] == expected, k
        assert report["detected_by"].startswith(("firmware E2E", "plant E2E"))
        assert report["detected_at_s"] >= report["injected_at_s"]
    else:  # late commands: consecutive counters, nothing for E2E to see
        assert report["detected_by"] == NOT_DETECTED


@pytest.mark.timeout(300)
def test_a_long_measurement_silence_in_lockstep_ends_in_the_firmwares_safe_request(
        short_path) -> None:
    """1 ms of measurement silence (40 periods): the resumed counters are 41 ahead, more than
    e2e_max_delta_counter; the firmware's clock did not run (lockstep), so its receiver never
    resynchronises (``[link] resync_silence_periods`` counts its own periods) and after
    max_invalid_measurements frames it requests the safe state; lockstep equals offline."""
    config = _config(short_path, "silence@0.004+0.001:target=measurement")
    twin = simulate(config)
    twin_trace = trace_arrays(config, twin.plant, twin.firmware)
    run = run_lockstep(config)
    assert_columns_equal(run.trace, twin_trace)
    fw = run.firmware.counters
    assert fw.safe_state_requests == 1
    assert fw.resyncs == 0
    k_end = 0.005 / T_S + config.link.max_invalid_measurements
    steps = len(twin_trace["i_q"])  # the plant's watchdog ended the run early
    assert k_end < steps < config.steps


@pytest.mark.timeout(300)
def test_what_the_firmware_detects_after_its_safe_request_is_stamped_at_its_time(
        short_path) -> None:
    """Three corrupt measurements in a row (max_invalid_measurements = 3) make the firmware
    request the safe state at ~4.1 ms; the next good one is 4 counters on, a loss it bridges,
    so it keeps taking measurements through the plant's 5 ms safe hold. A duplicate fault
    from 6 ms is then detected by its receiver *at 6 ms*: after the request the firmware's
    time base still follows the measurements it takes (it stood at the request's step
    before, so this detection fell before its fault and read "not detected"); lockstep
    equals offline."""
    config = BenchConfig.from_toml(short_path(keys={"link": {"max_invalid_measurements": "3"}}))
    config = config.with_faults([
        parse_cli_fault("corrupt_crc@0.004+0.000075:every=1,target=measurement"),
        parse_cli_fault("duplicate@0.006+0.001:every=3,target=measurement")])
    twin = simulate(config)
    run = run_lockstep(config)
    assert_columns_equal(run.trace, trace_arrays(config, twin.plant, twin.firmware))
    assert run.firmware.counters.safe_state_requests == 1
    end = config.steps * T_S
    offline = fault_section(config.faults, twin.link_faults or {}, run_end_s=end, period_s=T_S)
    nodes = {"plant": run.plant.faults_json(), "firmware": run.firmware.faults_json()}
    assert fault_section(config.faults, nodes, run_end_s=end, period_s=T_S) == offline
    dup = offline[1]
    assert dup["detected_by"] == "firmware E2E receiver: Measurement rejected", dup
    assert 0.006 <= dup["detected_at_s"] <= 0.007, dup


@pytest.mark.timeout(300)
def test_offline_run_with_an_inert_fault_equals_the_compiled_loop(short_path) -> None:
    # the frame-level twin and the compiled loop are the same physics, bit for bit
    config = _config(short_path, "drop@0.011:every=100000")
    clean = dataclasses.replace(config, faults=dataclasses.replace(config.faults, entries=()))
    a, b = simulate(config), simulate(clean)
    ta, tb = trace_arrays(config, a.plant, a.firmware), trace_arrays(clean, b.plant, b.firmware)
    assert_columns_equal(ta, tb)


def test_a_silence_accounts_for_the_heartbeats_it_swallows() -> None:
    """A node's silence also withholds its heartbeats (10 Hz, whenever one falls in the
    window): the counter gap the peer then counts is injected, not unexplained."""
    schedule = BenchConfig.from_toml(FOC).with_faults(
        [parse_cli_fault("silence@0.001+0.001:target=measurement")]).faults
    codec, peer = Codec(), FrameReceiver(Codec())
    inj = node_injectors(schedule, codec, "plant", pwm=True, period=T_S, seed=1)
    for i, k in enumerate(range(0, 200, 10)):  # a heartbeat every 10 steps, 8 in the window
        hb = Heartbeat(role=NodeRole.PLANT, state=NodeState.RUNNING, counter=i,
                       dbc_hash=codec.layout_hash & 0xFFFF)
        for fid, data in inj.emit("PlantHeartbeat", k, codec.encode_heartbeat(hb)):
            peer.handle(fid, data, k * T_S)
    counted = peer.stats
    assert counted.lost + counted.out_of_order > 0  # the peer saw the gap
    injected = inj.injected()
    assert (injected["lost"], injected["out_of_order"]) == (counted.lost, counted.out_of_order)
