"""Any motor, any load: the shipped motors on designed defaults, and a model mismatch.

Full working cycles (0.35 s) of the two non-paper motors with every controller, all gains,
weights and covariances designed from the motor (none in the files).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hil.config import BenchConfig, inline_scenario
from hil.report.load_bound import load_step_bounds
from hil.report.metrics import compute_metrics, run_load_settling
from hil.runtime.offline import simulate

CONFIGS = Path(__file__).resolve().parents[2] / "bench_configs"
MOTORS = ("servo_heavy_regen", "small_24v_4pp")
KINDS = ("mpc_position", "mpc_speed_p", "foc")


def _doc(name: str) -> dict[str, Any]:
    """A shipped config as a document, its scenario file (if it names one) inlined."""
    path = CONFIGS / f"{name}.toml"
    return inline_scenario(tomllib.loads(path.read_text(encoding="utf-8")), path, str(path))


def _run(doc: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    config = BenchConfig.from_dict(doc, source="test.toml")
    result = simulate(config)
    return result, compute_metrics(config, result.plant, result.samples, result.firmware,
                                   result.loop_wall_s)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("motor", MOTORS)
def test_designed_defaults_track_on_another_motor(motor: str, kind: str) -> None:
    doc = _doc(motor)
    assert set(doc["controller"]) == {"kind", "i_max"}  # nothing tuned by hand
    doc["controller"]["kind"] = kind
    result, metrics = _run(doc)
    assert metrics["position_error_rms_rad"] <= 1e-3
    # the cycle uses >= 80 % of the current limit
    assert metrics["current_peak_a"] >= 0.8 * doc["controller"]["i_max"]
    if kind == "foc":
        return
    # the issue's bound after both load steps (at speed, and at standstill), seed 1: the
    # two-mode load observer (firmware_model.load_observer) settles in 1.8-2.6 ms here
    for settling in run_load_settling(result.plant, result.firmware):
        assert settling.settle_s is not None, settling
        assert settling.settle_s <= 3e-3, settling


def _settling(doc: dict[str, Any]) -> list[Any]:
    result, _m = _run(doc)
    return run_load_settling(result.plant, result.firmware)


@pytest.mark.parametrize("kind", ["mpc_position", "mpc_speed_p"])
@pytest.mark.parametrize("motor", MOTORS)
def test_the_ekf_alone_does_not_settle_at_standstill(motor: str, kind: str) -> None:
    """Without the two-mode observer (``load_quiet_settling_s = 0``) the EKF's own
    estimate, reading each count as a Gaussian of its centre, never stays inside +-5 %
    of the standstill step: its std there is 0.18 / 0.011 N*m (heavy / small) against
    bands of +-0.050 / 0.0025 N*m. The control is the same either way: the observer only
    supplies the firmware's load estimate (test_load_observer_leaves_the_control_alone)."""
    doc = _doc(motor)
    doc["controller"]["kind"] = kind
    doc["controller"]["ekf"] = {"load_quiet_settling_s": 0.0}
    at_standstill = _settling(doc)[1]
    assert at_standstill.settle_s is None, at_standstill


def _standstill_noise(counts: int) -> float:
    doc = _doc("paper_mpc_position_designed")
    doc["sensors"]["encoder_counts"] = counts
    doc["controller"].setdefault("ekf", {})["load_quiet_settling_s"] = 0.0  # the EKF alone
    result, _m = _run(doc)
    t = np.asarray(result.plant.t)
    return float(np.std(np.asarray(result.firmware.t_load_hat)[t >= 0.31]))


def test_standstill_load_noise_is_encoder_quantisation() -> None:
    """Why the EKF alone misses the standstill bound: the design keeps its poles for any
    encoder (r_theta and the q's scale with one count^2), so halving the resolution
    changes only the angle's rounding, and the estimate's noise at standstill follows it
    (measured 0.047 -> 0.116 N*m, x2.5). The bound 1.6x leaves room for what does not
    scale with the count (current noise: k_t sigma = 0.0035 N*m)."""
    fine, coarse = _standstill_noise(65536), _standstill_noise(32768)
    assert coarse >= 1.6 * fine, (fine, coarse)


@pytest.mark.parametrize("name", ["paper_mpc_position_designed", *MOTORS])
def test_the_counts_hold_the_standstill_load_inside_the_band_2_ms_after_the_step(
        name: str) -> None:
    """Why the standstill bound could be met with a 16-bit encoder: 2 ms after the
    standstill step, every load that fits all counts since 5 ms before it (the torque from
    the measured currents, hil.report.load_bound) lies inside +-5 % of the step. Measured
    half-widths there: 0.0053 / 0.0070 / 0.0014 N*m against bands of 0.010 / 0.050 /
    0.0025 (paper / heavy / small, designed MPC, seed 1), so the bound ``<= band`` has 1.9x,
    7x and 1.8x room. 0.5 ms after the step the counts have not yet seen it: 0.36 / 0.92 /
    0.076 N*m, 18-36x the band (asserted > band: the analysis tells the two apart)."""
    doc = _doc(name)
    config = BenchConfig.from_dict(doc, source="test.toml")
    result = simulate(config)
    bounds = load_step_bounds(config.motor, config.sensors.encoder_counts, result.plant,
                              (0.5e-3, 2e-3))
    early, late = bounds[2], bounds[3]  # the second step: the rotor at standstill
    assert late.t_step == pytest.approx(0.3)
    assert abs(result.plant.omega[-1]) < 1.0
    band = 0.05 * abs(late.step)
    assert late.below <= 0.0 <= late.above  # the truth fits every count
    assert late.half_width <= band, late
    assert early.half_width > band, early


MISMATCH_CONFIGS = ("paper_mpc_position_designed", "paper_mpc_speed_p", "paper_foc")


@pytest.mark.parametrize("name", MISMATCH_CONFIGS)
def test_model_mismatch_costs_at_most_twice_the_error(name: str) -> None:
    """Plant J +20 %, R +30 %, and a 2 deg (electrical) encoder misalignment the firmware
    does not know, on the paper motor (i_max 52 A: the heavier rotor needs 45 A for the
    ramp, which the paper's 40 A cannot give). 2x is the issue's bound; the ratio is
    above 1 (the mismatch costs something). The designed EKF allows for a 25 % J error
    (``j_uncertainty``), which the MPCs' cost and FOC's speed loop take up through the
    load estimate: measured 1.65x (full MPC), 1.95x (P+MPC), 1.82x (FOC; seeds 2-4
    1.72-1.82x; 2.32x before FOC fed the load estimate and the resistive drop forward)."""
    doc = _doc(name)
    doc["controller"]["i_max"] = 52.0
    _, matched = _run(doc)
    m = doc["motor"]
    doc["firmware"] = {"motor": {"j_rotor": m["j_rotor"], "r_s": m["r_s"],
                                 "encoder_offset_el_deg": 2.0}}
    m["j_rotor"] *= 1.2
    m["r_s"] *= 1.3
    _, mismatched = _run(doc)
    ratio = mismatched["position_error_rms_rad"] / matched["position_error_rms_rad"]
    assert 1.0 < ratio <= 2.0, ratio
