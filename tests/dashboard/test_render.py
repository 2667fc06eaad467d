"""render(snapshot): what a capture console (fixed width, no colour) shows."""

from __future__ import annotations

import re
from dataclasses import replace
from typing import TYPE_CHECKING

import pytest
from rich.cells import cell_len

from hil.dashboard.render import fmt_seconds, render, sparkline
from hil.dashboard.state import DashboardState
from hil.link.frames import Fault, NodeRole, NodeState
from hil.link.wire import BitTiming

from .conftest import ManualClock, Source, capture

if TYPE_CHECKING:
    from hil.dashboard.snapshot import DashboardSnapshot
    from hil.link.codec import Codec

STALE_TAG = re.compile(r"stale( \d|$)", re.MULTILINE)
"""A stale tag (the footer's "stale after 1 s" is not one)."""


def _lines(text: str) -> list[str]:
    return text.rstrip("\n").split("\n")


def _screen(snapshot: DashboardSnapshot, width: int = 100) -> str:
    """The dashboard of ``snapshot`` laid out for, and printed on, a ``width``-column console."""
    return capture(render(snapshot, width=width), width=width)


@pytest.fixture
def running(source: Source, state: DashboardState) -> DashboardState:
    source.run(1200)
    return state


def test_running_bench_shows_values_with_units(running: DashboardState) -> None:
    out = _screen(running.snapshot())
    # last truth/telemetry group: k = 1190, theta = 11.9 rad, ref + 0.5 mrad
    assert "11.9000 rad" in out
    assert "ref 11.9005" in out
    assert re.search(r"e \+0\.50\d mrad", out)  # float32 on the wire
    assert "150.00 rad/s" in out
    assert "ref 150.50" in out
    assert "e +0.500 rad/s" in out
    assert "0.400 N·m" in out
    assert "est 0.375" in out
    assert "e -0.025 N·m" in out
    assert "+0.25 A" in out  # i_d
    assert "+12.50 A" in out  # i_q
    assert "-1.00 A" in out  # i_b = -32 codes
    assert "17.5 µs" in out  # compute time
    assert "latency p50 300 µs" in out
    assert "period  p50 1.00 ms" in out
    assert "late 0" in out
    assert "f_sw" in out
    assert "kHz" in out
    assert "lost 0  dup 0  ooo 0  corrupt 0" in out
    assert "n/a (virtual)" in out
    assert "plant    RUNNING" in out
    assert "firmware RUNNING" in out
    assert "meas 1.00k" in out
    assert not STALE_TAG.search(out)
    assert "● live" in out


def test_fits_80_by_24(running: DashboardState, source: Source) -> None:
    # the next alive counters after run(1200) (0..11): E2E-checked, so in sequence
    source.heartbeat(NodeRole.PLANT, NodeState.SAFE_STATE, 12,
                     faults=Fault.NO_COMMAND | Fault.LOST_FRAMES)
    source.heartbeat(NodeRole.FIRMWARE, NodeState.FAULT, 12,
                     faults=Fault.NO_MEASUREMENT | Fault.DEADLINE_MISS, dbc_hash=1)
    out = _screen(running.snapshot(), 80)
    lines = _lines(out)
    assert max(cell_len(line) for line in lines) <= 80
    assert len(lines) <= 23  # one spare row under a 24-row terminal
    assert "FAULT: NO_COMMAND, LOST_FRAMES" in out
    assert "FAULT: NO_MEASUREMENT, DEADLINE_MISS" in out
    assert "DBC MISMATCH" in out
    assert "11.9000 rad" in out
    assert "latency p50 300 µs" in out


def test_fault_state_is_shown(source: Source, state: DashboardState) -> None:
    source.heartbeat(NodeRole.PLANT, NodeState.SAFE_STATE, 0, faults=Fault.NO_COMMAND)
    out = _screen(state.snapshot())
    (line,) = [ln for ln in _lines(out) if "plant" in ln]
    assert "SAFE_STATE" in line
    assert "FAULT: NO_COMMAND" in line
    assert "firmware no heartbeat yet" in out


def test_stale_values_are_tagged_after_stale_after(
        running: DashboardState, clock: ManualClock) -> None:
    clock.advance(0.5)
    assert not STALE_TAG.search(_screen(running.snapshot()))
    clock.advance(1.0)
    out = _screen(running.snapshot())
    (theta_line,) = [ln for ln in _lines(out) if "θ" in ln]
    assert "11.9000 rad" in theta_line  # still shown, but marked
    assert "stale 1.5" in theta_line
    (plant,) = [ln for ln in _lines(out) if ln.lstrip("│ ").startswith("plant")]
    assert "stale" in plant
    assert "latency" in out
    assert "stale 1.5" in out
    assert "all stale" in out


def test_paused_indicator(running: DashboardState) -> None:
    live = _screen(running.snapshot(), 80)
    assert "PAUSED" not in live
    paused = _screen(replace(running.snapshot(), paused=True), 80)
    assert "⏸ PAUSED" in _lines(paused)[0]
    assert "p resume" in paused


def test_empty_snapshot_renders_placeholders(codec: Codec, clock: ManualClock) -> None:
    out = _screen(DashboardState(codec, clock=clock).snapshot(), 80)
    assert "—" in out
    assert "no heartbeat yet" in out
    assert "no frames yet" in out
    assert max(cell_len(line) for line in _lines(out)) <= 80


def test_pwm_command_shows_pwm(source: Source, state: DashboardState) -> None:
    source.measurement(1)
    source.pwm(1, (0, 2048, 4095))
    out = _screen(state.snapshot())
    assert "PWM 0.00/0.50/1.00" in out
    (cmd,) = [ln for ln in _lines(out) if "cmd" in ln]
    assert cmd.count("PWM") == 2


def test_wide_layout_has_the_frame_table_and_bus_load(codec: Codec, clock: ManualClock) -> None:
    state = DashboardState(codec, clock=clock, timing=BitTiming(bitrate=500_000),
                           control_period=25e-6)
    source = Source(codec, state, clock)
    source.run(1500)
    out = _screen(state.snapshot(), 150)
    assert "0x021" in out
    assert "0x022" in out
    (meas,) = [ln for ln in _lines(out) if "0x021" in ln]
    assert "1500" in meas
    assert "1.00k/s" in meas
    assert "%" in meas
    assert "est 14.9005" in out  # estimates column only in the wide layout
    assert "of classic CAN 500 kbit/s" in out
    assert max(cell_len(line) for line in _lines(out)) <= 150


def test_lost_and_corrupt_counts_are_shown(source: Source, state: DashboardState) -> None:
    source.measurement(0)
    source.measurement(3)
    out = _screen(state.snapshot(), 80)
    assert "lost 2" in out


def test_sparkline_and_time_format() -> None:
    assert sparkline([1.0, 2.0, 3.0], 5) == "▁▅█  "
    assert sparkline([2.0, 2.0], 2) == "▄▄"
    assert sparkline([float("nan")], 2) == "  "
    assert fmt_seconds(999.7e-6) == "1.00 ms"
    assert fmt_seconds(12.34e-6) == "12.3 µs"
    assert fmt_seconds(float("nan")) == "—"
