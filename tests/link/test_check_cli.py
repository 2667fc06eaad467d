"""``hil check``: figures and verdicts for the paper configs (exit codes per docs/design/spec.md
§5)."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.cli.main import main
from hil.link.budget import check_link

REPO = Path(__file__).resolve().parents[2]
MPC = str(REPO / "bench_configs" / "paper_mpc_position_designed.toml")
FOC = str(REPO / "bench_configs" / "paper_foc.toml")
PHYSICAL = ["-i", "pcan", "-c", "PCAN_USBBUS1"]

# hil check --mode realtime answers from the link budget alone: no real-time run here
pytestmark = [pytest.mark.timeout(60), pytest.mark.not_real_time]


def test_lockstep_on_a_virtual_bus_is_never_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", MPC, "--mode", "lockstep"]) == 0
    out = capsys.readouterr().out
    assert "never refused" in out
    assert "Measurement" in out
    assert "111..135" in out


def _realtime(config: str, *extra: str) -> list[str]:
    """``hil check CONFIG --mode realtime`` on a physical 1 Mbit/s bus, background frames
    (telemetry, truth, heartbeats) off, then ``extra``."""
    return ["check", config, "--mode", "realtime", *PHYSICAL, "-b", "1000000",
            "--telemetry-rate", "0", "--truth-rate", "0", "--heartbeat-rate", "0", *extra]


def test_realtime_mpc_on_a_physical_bus_is_refused_with_the_achievable_period(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(_realtime(MPC)) == 2
    captured = capsys.readouterr()
    assert "achievable period" in captured.err
    assert "240.0 µs" in captured.err  # 135 + 105 bits at 1 Mbit/s


def test_realtime_fits_when_time_scale_is_large_enough() -> None:
    assert main(_realtime(MPC, "--time-scale", "9.5")) == 2
    assert main(_realtime(MPC, "--time-scale", "9.6")) == 0  # 240 µs


def test_foc_on_can_fd(capsys: pytest.CaptureFixture[str]) -> None:
    args = _realtime(FOC, "--fd", "--data-bitrate", "5000000")
    assert main(args) == 2  # 113 µs worst round trip > 100 µs PWM period
    assert "113.2 µs" in capsys.readouterr().err
    assert main([*args, "--time-scale", "1.2"]) == 0


def test_background_that_fills_the_bus_is_named(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(
        ["check", FOC, "--mode", "realtime", *PHYSICAL, "-b", "500000", "--time-scale", "1"]
    )
    assert code == 2
    assert "background frames alone" in capsys.readouterr().err
    # the nodes' telemetry scales with the time scale: at 100 it leaves room on the bus
    code = main(
        ["check", FOC, "--mode", "realtime", *PHYSICAL, "-b", "500000", "--time-scale", "100"]
    )
    assert "background frames alone" not in capsys.readouterr().err


def test_realtime_on_the_hub_below_its_round_trip_is_refused() -> None:
    c = check_link(
        realtime=True,
        interface="auto",
        channel=None,
        bitrate=None,
        fd=False,
        data_bitrate=None,
        control_period=25e-6,
        time_scale=1.0,
    )
    assert c.refused
    assert "minimum round trip" in c.reasons[0]
    ok = check_link(
        realtime=True,
        interface="remote",
        channel="ws://127.0.0.1:1/",
        bitrate=None,
        fd=False,
        data_bitrate=None,
        control_period=25e-6,
        time_scale=100.0,
    )
    assert not ok.refused
    assert ok.budget is None


def test_physical_lockstep_reports_the_step_rate() -> None:
    c = check_link(
        realtime=False,
        interface="pcan",
        channel="PCAN_USBBUS1",
        bitrate=None,
        fd=False,
        data_bitrate=None,
        control_period=25e-6,
    )
    assert not c.refused
    assert any("500 kbit/s" in n for n in c.notes)
    assert any("steps/s" in n for n in c.notes)
    too_fast = check_link(
        realtime=False,
        interface="pcan",
        channel="PCAN_USBBUS1",
        bitrate=2_000_000,
        fd=False,
        data_bitrate=None,
        control_period=25e-6,
    )
    assert too_fast.refused
