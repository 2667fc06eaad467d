"""The paper's claims as acceptance tests, written with the bench's pytest plugin.

The five shipped configs on the full working cycle (``scenarios/paper_cycle.toml``). The
same file runs in every mode it declares::

    pytest tests/runtime/test_closed_loop.py                       # offline (default)
    pytest tests/runtime/test_closed_loop.py --hil-mode lockstep   # two processes, a bus
    pytest tests/runtime/test_closed_loop.py --hil-mode lockstep \\
        --hil-interface socketcan --hil-channel vcan0              # on vcan0 (CI VM)

Lockstep reproduces offline bit for bit, so the claims hold identically there. Real time
is not declared: the paper configs apply each vector in the period it was computed for
(actuation delay 0), which only lockstep and offline do.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest

from hil.report.metrics import load_step_settling, speed_dip

if TYPE_CHECKING:
    from collections.abc import Callable

    from hil.testing import BenchRun, HilBench

pytestmark = pytest.mark.hil_modes("offline", "lockstep")

CONFIGS = Path(__file__).resolve().parents[2] / "bench_configs"


@pytest.fixture(scope="module")
def runs(hil_bench_module: HilBench) -> dict[str, BenchRun]:
    """Paper runs by config name, each run once per module when a test first needs it."""
    return {}


@pytest.fixture
def paper(runs: dict[str, BenchRun], hil_bench_module: HilBench,
          hil_record: Callable[[BenchRun], BenchRun]) -> Callable[[str], BenchRun]:
    """``paper(name)``: the full paper cycle of ``bench_configs/<name>.toml``."""

    def get(name: str) -> BenchRun:
        if name not in runs:
            runs[name] = hil_bench_module.run(CONFIGS / f"{name}.toml", name=name)
        return hil_record(runs[name])

    return get


@pytest.mark.parametrize("name", ["paper_mpc_position_el", "paper_mpc_position_designed",
                                  "paper_mpc_speed_p", "paper_foc"])
def test_position_error_rms_within_target(paper: Callable[[str], BenchRun], name: str) -> None:
    # docs/design/spec.md §1 "what good looks like": ~1e-3 rad or better; 1.5e-3 leaves room for
    # seeds
    paper(name).metric_below("position_error_rms_rad", 1.5e-3)


def test_foc_has_the_lowest_q_current_ripple(paper: Callable[[str], BenchRun]) -> None:
    names = ("paper_mpc_position_si", "paper_mpc_position_el", "paper_mpc_position_designed",
             "paper_mpc_speed_p", "paper_foc")
    ripple = {name: paper(name).metrics["iq_ripple_a"] for name in names}
    assert min(ripple, key=ripple.__getitem__) == "paper_foc", ripple


def test_p_plus_mpc_is_within_10_percent_of_full_mpc(paper: Callable[[str], BenchRun]) -> None:
    full = paper("paper_mpc_position_designed").metrics["position_error_rms_rad"]
    p_mpc = paper("paper_mpc_speed_p").metrics["position_error_rms_rad"]
    assert abs(p_mpc - full) <= 0.10 * full, (p_mpc, full)


def test_table_ii_in_si_units_oscillates(paper: Callable[[str], BenchRun]) -> None:
    si = paper("paper_mpc_position_si")
    el = paper("paper_mpc_position_el")
    assert si.metrics["position_error_rms_rad"] > 10 * el.metrics["position_error_rms_rad"]
    assert si.metrics["position_error_max_rad"] > 0.02  # the ±0.035 rad of zeta ~ 0.07
    # and it really oscillates: the error changes sign many times
    e = si.signal("position_error")
    big = e[np.abs(e) > 0.005]
    assert np.count_nonzero(np.diff(np.sign(big))) >= 4


def test_mpc_beats_foc_in_speed_tracking(paper: Callable[[str], BenchRun]) -> None:
    foc = paper("paper_foc").metrics["speed_error_rms_rad_s"]
    for name in ("paper_mpc_position_designed", "paper_mpc_speed_p"):
        assert paper(name).metrics["speed_error_rms_rad_s"] < foc, name


@pytest.mark.parametrize("name", ["paper_mpc_position_designed", "paper_mpc_speed_p"])
def test_load_estimate_settles_within_3_ms_of_the_step_at_speed(
        paper: Callable[[str], BenchRun], name: str) -> None:
    run = paper(name)
    settling = load_step_settling(run.signal("t"), run.signal("t_load_hat"),
                                  run.signal("t_load"))
    assert [round(s.t_step, 6) for s in settling] == [0.15, 0.3]
    # at 200 rad/s: the designed observer (load_settling_s = 1.5 ms; the trailing 0.5 ms
    # mean adds ~0.25 ms) within the 3 ms
    at_speed = settling[0]
    assert at_speed.settle_s is not None
    assert at_speed.settle_s <= 3e-3, (at_speed, run.artifacts)
    # the estimate's mean error over 0.17-0.20 s and 0.32-0.35 s
    run.metric_below("load_torque_estimate_error_nm", 0.01)


@pytest.mark.parametrize("name", ["paper_mpc_position_designed", "paper_mpc_speed_p"])
def test_load_estimate_settles_within_3_ms_of_the_step_at_standstill(
        paper: Callable[[str], BenchRun], name: str) -> None:
    """The two-mode load observer (firmware_model.load_observer): 2.13 / 2.02 ms on seed 1
    (paper_mpc_position_designed / paper_mpc_speed_p); the EKF alone never settles there."""
    run = paper(name)
    at_standstill = load_step_settling(run.signal("t"), run.signal("t_load_hat"),
                                       run.signal("t_load"))[1]
    assert at_standstill.settle_s is not None
    assert at_standstill.settle_s <= 3e-3, (at_standstill, run.artifacts)


def test_speed_dip_at_the_load_step_of_designed_mpc(paper: Callable[[str], BenchRun]) -> None:
    run = paper("paper_mpc_position_designed")
    dip = speed_dip(run.signal("t"), run.signal("omega_ref"), run.signal("omega"),
                    (0.15, 0.17))
    assert dip <= 0.6  # issue 12: 0.78 with the earlier hand-tuned EKF, 0.43 designed


def test_foc_current_reaches_its_limit_after_the_voltage_limited_rise(
        paper: Callable[[str], BenchRun]) -> None:
    """At the ramp's start i_q* sits at i_max = 40 A (the ramp needs 37.8 A and the position
    error saturates the speed PI). The current loop closes at 1/(2 T_pwm) = 5 krad/s
    (0.2 ms), so 1.5 ms after the rise the current is at its reference. Without the
    resistive-drop feed-forward the PI's integral, held by the voltage limit during the
    rise, supplied R i_q afterwards and the current crept up with L/R = 2.75 ms: 39.0-39.3 A
    mean over this window (seeds 1-3); now 40.2-40.4 A (PWM-centre samples)."""
    run = paper("paper_foc")
    t = run.signal("t")
    window = (t >= 0.0065) & (t < 0.0085)
    assert float(np.mean(run.signal("i_q")[window])) >= 39.7


def test_foc_has_no_load_estimate_in_its_log(paper: Callable[[str], BenchRun]) -> None:
    assert paper("paper_foc").metrics["load_torque_estimate_error_nm"] is None
