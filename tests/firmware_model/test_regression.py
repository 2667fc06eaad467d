"""Seeded closed loop against a committed trace (gem-style regression).

Regenerate after an intended behaviour change with
``FIRMWARE_REGRESSION_UPDATE=1 .venv/bin/pytest tests/firmware_model/test_regression.py``
and say why in the commit message.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest

from firmware_model.config import ControllerKind
from firmware_model.ekf import unpack_cov
from firmware_model.firmware import build_firmware
from firmware_model.signals import GateCommand
from firmware_model.transforms import state_voltages
from firmware_model.weights import WeightReading, paper_weights

DATA = Path(__file__).parent / "data"
STEPS = 2400  # 60 ms: start of the ramp, current limit, end of the ramp


@pytest.mark.parametrize("kind", ["mpc_position", "mpc_speed_p"])
def test_closed_loop_matches_committed_trace(mpc_config, plant_factory, kind: str) -> None:  # type: ignore[no-untyped-def]
    cfg = mpc_config
    if kind == "mpc_speed_p":
        cfg = dataclasses.replace(
            cfg,
            kind=ControllerKind.MPC_SPEED_P,
            weights=paper_weights(WeightReading.ELECTRICAL, cfg.motor.p, speed_variant=True),
        )
    fw = build_firmware(cfg)
    plant = plant_factory(cfg.t_s, seed=3)
    volts = state_voltages(cfg.u_dc)
    rows = []
    for _ in range(STEPS):
        cmd = fw.step(plant.measure())
        assert isinstance(cmd, GateCommand)
        plant.advance(*volts[cmd.vector])
        log = fw.log
        rows.append((cmd.vector, log.theta_hat, log.omega_hat, log.t_load_hat, log.i_q_hat))
    got = np.array(rows)
    # the covariance of the closed loop is still symmetric positive definite
    P = np.array(unpack_cov(fw.state_estimate[1]))  # type: ignore[attr-defined]
    np.linalg.cholesky(P)
    path = DATA / f"regression_{kind}.npz"
    if os.environ.get("FIRMWARE_REGRESSION_UPDATE"):
        DATA.mkdir(exist_ok=True)
        np.savez_compressed(path, trace=got)
    want = np.load(path)["trace"]
    np.testing.assert_array_equal(got[:, 0], want[:, 0])
    np.testing.assert_allclose(got[:, 1:], want[:, 1:], rtol=1e-9, atol=1e-9)
