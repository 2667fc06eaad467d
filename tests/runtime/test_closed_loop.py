"""The paper's comparisons as tests: the five shipped configs on the full working cycle.

The offline loop is the lockstep bench's twin, so these hold for the bench as well.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hil.config import BenchConfig
from hil.report.metrics import compute_metrics, load_step_settling, speed_dip
from hil.runtime.offline import RunResult, simulate

CONFIGS = Path(__file__).resolve().parents[2] / "bench_configs"
NAMES = ("paper_mpc_position_si", "paper_mpc_position_el", "paper_mpc_position_designed",
         "paper_mpc_speed_p", "paper_foc")


@pytest.fixture(scope="module")
def runs() -> dict[str, tuple[RunResult, dict[str, Any]]]:
    out = {}
    for name in NAMES:
        config = BenchConfig.from_toml(CONFIGS / f"{name}.toml")
        result = simulate(config)
        out[name] = (result, compute_metrics(config, result.plant, result.samples,
                                             result.firmware, result.loop_wall_s))
    return out


@pytest.mark.parametrize("name", ["paper_mpc_position_el", "paper_mpc_position_designed",
                                  "paper_mpc_speed_p", "paper_foc"])
def test_position_error_rms_within_target(runs, name: str) -> None:  # type: ignore[no-untyped-def]
    assert runs[name][1]["position_error_rms_rad"] <= 1.5e-3


def test_foc_has_the_lowest_q_current_ripple(runs) -> None:  # type: ignore[no-untyped-def]
    ripple = {name: m["iq_ripple_a"] for name, (_, m) in runs.items()}
    assert min(ripple, key=ripple.__getitem__) == "paper_foc"


def test_p_plus_mpc_is_within_10_percent_of_full_mpc(runs) -> None:  # type: ignore[no-untyped-def]
    full = runs["paper_mpc_position_designed"][1]["position_error_rms_rad"]
    p_mpc = runs["paper_mpc_speed_p"][1]["position_error_rms_rad"]
    assert abs(p_mpc - full) <= 0.10 * full


def test_table_ii_in_si_units_oscillates(runs) -> None:  # type: ignore[no-untyped-def]
    si = runs["paper_mpc_position_si"][1]
    assert si["position_error_rms_rad"] > 10 * runs["paper_mpc_position_el"][1][
        "position_error_rms_rad"]
    assert si["position_error_max_rad"] > 0.02  # the ±0.035 rad oscillation of zeta ~ 0.07
    # and it really oscillates: the error changes sign many times
    result = runs["paper_mpc_position_si"][0]
    e = np.asarray(result.firmware.theta_ref) - np.asarray(result.plant.theta)
    big = e[np.abs(e) > 0.005]
    assert np.count_nonzero(np.diff(np.sign(big))) >= 4


def test_mpc_beats_foc_in_speed_tracking(runs) -> None:  # type: ignore[no-untyped-def]
    foc = runs["paper_foc"][1]["speed_error_rms_rad_s"]
    for name in ("paper_mpc_position_designed", "paper_mpc_speed_p"):
        assert runs[name][1]["speed_error_rms_rad_s"] < foc


@pytest.mark.parametrize("name", ["paper_mpc_position_designed", "paper_mpc_speed_p"])
def test_load_estimate_settles_within_3_ms_of_the_step_at_speed(runs, name: str) -> None:  # type: ignore[no-untyped-def]
    result, metrics = runs[name]
    settling = load_step_settling(np.asarray(result.plant.t),
                                  np.asarray(result.firmware.t_load_hat),
                                  np.asarray(result.plant.t_load))
    assert [round(s.t_step, 6) for s in settling] == [0.15, 0.3]
    # at 200 rad/s: the designed observer (load_settling_s = 1.5 ms; the trailing 0.5 ms
    # mean adds ~0.25 ms) within the 3 ms
    at_speed = settling[0]
    assert at_speed.settle_s is not None
    assert at_speed.settle_s <= 3e-3, at_speed
    # at standstill the rotor hunts over 1-3 encoder counts: the estimate's mean error
    # over 0.32-0.35 s stays small although its noise exceeds +-5 % of the 0.2 N*m step
    assert metrics["load_torque_estimate_error_nm"] < 0.01


@pytest.mark.xfail(strict=True, reason="issue 12, not met: at standstill the rotor hunts over "
                   "1-3 encoder counts; the 0.5 ms mean of T_l_hat leaves +-5 % of the 0.2 N*m "
                   "step (quantisation: tests/runtime/test_any_motor.py)")
@pytest.mark.parametrize("name", ["paper_mpc_position_designed", "paper_mpc_speed_p"])
def test_load_estimate_settles_within_3_ms_of_the_step_at_standstill(runs, name: str) -> None:  # type: ignore[no-untyped-def]
    result, _metrics = runs[name]
    at_standstill = load_step_settling(np.asarray(result.plant.t),
                                       np.asarray(result.firmware.t_load_hat),
                                       np.asarray(result.plant.t_load))[1]
    assert at_standstill.settle_s is not None
    assert at_standstill.settle_s <= 3e-3, at_standstill


def test_speed_dip_at_the_load_step_of_designed_mpc(runs) -> None:  # type: ignore[no-untyped-def]
    result, _metrics = runs["paper_mpc_position_designed"]
    dip = speed_dip(np.asarray(result.plant.t), np.asarray(result.firmware.omega_ref),
                    np.asarray(result.plant.omega), (0.15, 0.17))
    assert dip <= 0.6  # issue 12: 0.78 with the earlier hand-tuned EKF, 0.43 designed


def test_foc_has_no_load_estimate_in_its_log(runs) -> None:  # type: ignore[no-untyped-def]
    assert runs["paper_foc"][1]["load_torque_estimate_error_nm"] is None
