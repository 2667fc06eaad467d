"""The load-estimate claim of docs/results/load_estimate.md, over seeds 1-5 of the paper
cycle (``paper_mpc_position_designed``), with the issue's definition of settled: inside
+-5 % of the step or +-0.01 N*m, whichever is larger, from then on (every control step up
to the next load step or the end).

- The estimate the control uses (the EKF's load state: the MPC predicts with it) is not
  settled 40 ms after either step on any of the five seeds: its noise leaves the band
  again and again (at best it stays inside for the last few ms before the next step).
- The two-mode observer's estimate (telemetry and ``t_load_hat`` only, never the control)
  settles within 2.10 ms after the at-speed step and within 6.00 ms after the standstill
  step (worst: seed 2), and the control is the same with it and without it.

Offline and deterministic: the figures are exact, so the bounds are the measured worst
seed's (rounded up to the next 0.01 ms) and a change of either estimate shows here.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from types import ModuleType

ROOT = Path(__file__).resolve().parents[2]
SEEDS = (1, 2, 3, 4, 5)
CONFIG = "paper_mpc_position_designed"
OBSERVER_WORST_S = (2.10e-3, 6.00e-3)
"""At speed (0.4 N*m at 0.15 s, 200 rad/s) and at standstill (-0.2 N*m at 0.30 s)."""
EKF_NOT_WITHIN_S = 0.04
"""The EKF's estimate is not settled 40 ms after either step (the standstill step's window
is the 50 ms to the end of the cycle)."""


def _script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("load_estimate_script",
                                                  ROOT / "scripts" / "load_estimate.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


SCRIPT = _script()


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_controls_estimate_does_not_settle_and_the_observers_does() -> None:
    for seed in SEEDS:
        ekf = SCRIPT.measure(CONFIG, seed, observer=False)
        obs = SCRIPT.measure(CONFIG, seed, observer=True)
        assert [round(s.step_nm, 6) for s in ekf] == [0.4, -0.2]
        assert abs(ekf[0].omega_at_step) > 150.0  # at speed
        assert abs(ekf[1].omega_at_step) < 1.0  # at standstill
        # never, or only in the last moments before the next step (149.95 ms of 150)
        assert all(s.settle_s is None or s.settle_s > EKF_NOT_WITHIN_S for s in ekf), (seed,
                                                                                     ekf)
        for step, bound in zip(obs, OBSERVER_WORST_S, strict=True):
            assert step.settle_s is not None, (seed, step)
            assert step.settle_s <= bound + 1e-9, (seed, step)


def test_settled_means_inside_the_band_from_then_on() -> None:
    import numpy as np

    t = np.arange(10) * 1e-3
    true = np.array([0.0] * 3 + [0.4] * 7)  # a 0.4 N*m step at t = 3 ms: band 0.02 N*m
    est = np.array([0.0, 0.0, 0.0, 0.1, 0.39, 0.43, 0.41, 0.395, 0.40, 0.40])
    (step,) = SCRIPT.settling(t, est, true, np.zeros(10))
    assert step.settle_s == pytest.approx(3e-3)  # 0.43 at 5 ms was the last one outside
    est[-1] = 0.37
    (never,) = SCRIPT.settling(t, est, true, np.zeros(10))
    assert never.settle_s is None
