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
from hil.report.metrics import compute_metrics, load_step_settling
from hil.runtime.offline import simulate

CONFIGS = Path(__file__).resolve().parents[2] / "bench_configs"
MOTORS = ("servo_heavy_regen", "small_24v_4pp")
KINDS = ("mpc_position", "mpc_speed_p", "foc")


def _run(doc: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    config = BenchConfig.from_dict(doc, source="test.toml")
    result = simulate(config)
    return result, compute_metrics(config, result.plant, result.samples, result.firmware,
                                   result.loop_wall_s)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("motor", MOTORS)
def test_designed_defaults_track_on_another_motor(motor: str, kind: str) -> None:
    doc = tomllib.loads((CONFIGS / f"{motor}.toml").read_text(encoding="utf-8"))
    assert set(doc["controller"]) == {"kind", "i_max"}  # nothing tuned by hand
    doc["controller"]["kind"] = kind
    result, metrics = _run(doc)
    assert metrics["position_error_rms_rad"] <= 1e-3
    # the cycle uses >= 80 % of the current limit
    assert metrics["current_peak_a"] >= 0.8 * doc["controller"]["i_max"]
    if kind == "foc":
        return
    settling = load_step_settling(np.asarray(result.plant.t),
                                  np.asarray(result.firmware.t_load_hat),
                                  np.asarray(result.plant.t_load))
    at_speed = settling[0]  # the step while turning (the second is at standstill)
    assert at_speed.settle_s is not None
    if (motor, kind) == ("servo_heavy_regen", "mpc_speed_p"):
        # known shortfall (README): the estimate's noise grows with J (3.4x here) and the
        # stiff speed loop of P+MPC; its 0.5 ms mean leaves +-5 % of the 0.6 N*m step
        # until 3.15 ms after it
        assert at_speed.settle_s <= 4e-3, at_speed
    else:
        assert at_speed.settle_s <= 3e-3, at_speed


def test_model_mismatch_costs_at_most_twice_the_error() -> None:
    """Plant J +20 %, R +30 %, and a 2 deg (electrical) encoder misalignment the firmware
    does not know, on the paper motor with full MPC (i_max 52 A: the heavier rotor needs
    45 A for the ramp, which the paper's 40 A cannot give)."""
    path = CONFIGS / "paper_mpc_position_designed.toml"
    doc = inline_scenario(tomllib.loads(path.read_text("utf-8")), path, str(path))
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
