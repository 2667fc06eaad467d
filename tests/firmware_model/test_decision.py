"""firmware_model.decision: the cost of every candidate, and an observer fed another vector."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

from firmware_model.decision import apply_vector, candidate_costs
from firmware_model.firmware import MpcFirmware
from firmware_model.signals import Measurement
from hil.config import BenchConfig
from hil.report.outputs import trace_arrays
from hil.runtime.offline import simulate

if TYPE_CHECKING:
    import numpy as np

CONFIGS = Path(__file__).resolve().parents[2] / "bench_configs"


def _run(config: BenchConfig) -> dict[str, np.ndarray[Any, Any]]:
    result = simulate(config)
    return trace_arrays(config, result.plant, result.firmware)


def _measurements(config: BenchConfig, trace: dict[str, np.ndarray[Any, Any]]) -> list[Measurement]:
    lsb = config.firmware.sensors.adc_lsb
    return [Measurement(k % 256, round(a / lsb), round(b / lsb), int(e))
            for k, (a, b, e) in enumerate(zip(trace["i_a_meas"], trace["i_b_meas"],
                                              trace["encoder"], strict=True))]


@pytest.mark.not_real_time  # the real-time config's controller, simulated offline
@pytest.mark.parametrize("name", ["paper_mpc_position_designed", "paper_mpc_speed_p",
                                  "paper_mpc_realtime"])
def test_costs_are_the_kernels_costs(name: str) -> None:
    """The chosen vector is an argmin of the 8 costs and its cost is the kernel's, bit for
    bit; 7 costs what 0 costs (actuation delay 0 and 1, position and speed variants)."""
    config = BenchConfig.from_toml(CONFIGS / f"{name}.toml").with_duration(0.03)
    trace = _run(config)
    fw = MpcFirmware(config.firmware)
    distinct = 0
    for meas in _measurements(config, trace):
        vector = fw.step(meas).vector
        costs = candidate_costs(fw)
        assert len(costs) == 8
        assert costs[7] == costs[0]
        assert costs[vector] == min(costs)
        assert costs[vector] == fw.log.cost or math.isinf(fw.log.cost)
        distinct += len({c for c in costs if math.isfinite(c)}) > 1
    assert distinct > 0.9 * config.steps  # the costs really discriminate the candidates


def test_observer_fed_the_applied_vectors_estimates_as_the_firmware_that_applied_them() -> None:
    """The EKF does not depend on the cost weights: a model with other weights, fed the
    measurements *and vectors* of a run, must estimate exactly what that run's firmware
    estimated; without apply_vector its estimates drift apart (one disagreement
    cascades)."""
    base = BenchConfig.from_toml(CONFIGS / "paper_mpc_position_designed.toml")
    config = base.with_duration(0.03)
    trace = _run(config)
    other = replace_w4(config, 1.1)
    followed, free = MpcFirmware(other.firmware), MpcFirmware(other.firmware)
    disagreements = 0
    drift = 0.0
    for k, meas in enumerate(_measurements(config, trace)):
        applied = int(trace["vector"][k])
        disagreements += followed.step(meas).vector != applied
        apply_vector(followed, applied)
        free.step(meas)
        log = followed.log
        assert (log.theta_hat, log.omega_hat, log.t_load_hat) == (
            trace["theta_hat"][k], trace["omega_hat"][k], trace["t_load_hat"][k]), k
        drift = max(drift, abs(free.log.omega_hat - trace["omega_hat"][k]))
    assert disagreements > 0
    assert drift > 1e-6  # the unfed model is on its own trajectory


def replace_w4(config: BenchConfig, factor: float) -> BenchConfig:
    """``config`` with w4 scaled by ``factor``."""
    from dataclasses import replace

    fw = config.firmware
    assert fw.weights is not None
    weights = replace(fw.weights, w4=fw.weights.w4 * factor)
    return replace(config, firmware=replace(fw, weights=weights))


def test_apply_vector_rejects_a_non_state() -> None:
    config = BenchConfig.from_toml(CONFIGS / "paper_mpc_position_designed.toml")
    fw = MpcFirmware(config.firmware)
    with pytest.raises(ValueError, match="candidate_costs needs"):
        candidate_costs(fw)
    fw.step(Measurement(0, 0, 0, 0))
    with pytest.raises(ValueError, match=r"0\.\.7"):
        apply_vector(fw, 8)
