"""The firmware step: timing semantics, agreement with the numpy reference, log, reset."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest
from reference_mpc import ReferenceMpcFirmware

from firmware_model.config import ControllerKind, FirmwareConfig
from firmware_model.firmware import MpcFirmware, build_firmware
from firmware_model.signals import GateCommand, Measurement
from firmware_model.transforms import state_voltages
from firmware_model.weights import WeightReading, paper_weights

VOLTS = state_voltages(48.0)


def _variants(cfg: FirmwareConfig) -> list[FirmwareConfig]:
    speed = dataclasses.replace(
        cfg,
        kind=ControllerKind.MPC_SPEED_P,
        weights=paper_weights(WeightReading.ELECTRICAL, cfg.motor.p, speed_variant=True),
    )
    return [
        cfg,
        dataclasses.replace(cfg, actuation_delay_steps=1),
        speed,
        dataclasses.replace(speed, actuation_delay_steps=1),
    ]


def _run(fw, plant, n: int, delay: int):  # type: ignore[no-untyped-def]
    """Closed loop on the test plant honouring the actuation delay; returns (meas, vectors)."""
    applied = 0
    meas_list, vectors = [], []
    for _ in range(n):
        meas = plant.measure()
        cmd = fw.step(meas)
        assert isinstance(cmd, GateCommand)
        assert cmd.counter == meas.counter
        meas_list.append(meas)
        vectors.append(cmd.vector)
        if delay == 0:
            applied = cmd.vector
        plant.advance(*VOLTS[applied])
        if delay == 1:
            applied = cmd.vector
    return meas_list, vectors


@pytest.mark.parametrize("variant", range(4))
def test_scalar_firmware_matches_numpy_reference(mpc_config, plant_factory, variant: int) -> None:  # type: ignore[no-untyped-def]
    cfg = _variants(mpc_config)[variant]
    fw = MpcFirmware(cfg)
    plant = plant_factory(cfg.t_s, seed=variant)
    meas_list, vectors = _run(fw, plant, 3000, cfg.actuation_delay_steps)
    fw.reset()
    ref = ReferenceMpcFirmware(cfg)
    for meas, vector in zip(meas_list, vectors, strict=True):
        cmd_s = fw.step(meas)
        cmd_r = ref.step(meas)
        assert cmd_s.vector == vector  # deterministic after reset
        assert cmd_r.vector == cmd_s.vector
        ls, lr = fw.log, ref.log
        for name in ("theta_hat", "omega_hat", "t_load_hat", "i_d_hat", "i_q_hat", "theta_ref"):
            assert getattr(ls, name) == pytest.approx(getattr(lr, name), rel=1e-9, abs=1e-9)
        if math.isfinite(ls.cost):
            assert ls.cost == pytest.approx(lr.cost, rel=1e-7, abs=1e-12)
    # the loop really moved: the ramp starts at 5 ms
    assert plant.x[2] > 1.0


def test_log_refers_to_measurement_time(mpc_config) -> None:  # type: ignore[no-untyped-def]
    fw = build_firmware(mpc_config)
    meas = Measurement(counter=0, i_a_code=0, i_b_code=0, encoder_count=0)
    for _ in range(400):  # 400 steps of 25 us: the last handled t_k = 399 * 25 us
        fw.step(meas)
    t_k = 399 * mpc_config.t_s
    dt_ramp = t_k - 0.005
    assert fw.log.omega_ref == pytest.approx(4500.0 * dt_ramp)
    assert fw.log.alpha_ref == 4500.0
    assert math.isfinite(fw.log.cost)


def test_first_delayed_step_predicts_with_vector_zero(mpc_config) -> None:  # type: ignore[no-untyped-def]
    cfg = dataclasses.replace(mpc_config, actuation_delay_steps=1)
    fw = MpcFirmware(cfg)
    fw.step(Measurement(counter=0, i_a_code=0, i_b_code=0, encoder_count=0))
    # at rest with zero voltage applied the prediction to t_1 stays at rest
    x_c, _P = fw.state_estimate
    assert x_c[2] == pytest.approx(0.0, abs=1e-9)


def test_encoder_start_just_below_zero_is_not_a_turn_away(mpc_config) -> None:  # type: ignore[no-untyped-def]
    fw = build_firmware(mpc_config)
    fw.step(Measurement(counter=0, i_a_code=0, i_b_code=0, encoder_count=65535))
    # the centre of count -1: -1/2 count
    assert fw.log.theta_hat == pytest.approx(-0.5 * 2 * math.pi / 65536, abs=1e-6)


def test_extra_compute_delay_busy_waits(mpc_config) -> None:  # type: ignore[no-untyped-def]
    fw = build_firmware(dataclasses.replace(mpc_config, extra_compute_delay=2e-3))
    meas = Measurement(counter=0, i_a_code=0, i_b_code=0, encoder_count=0)
    t0 = time.perf_counter()
    fw.step(meas)
    assert time.perf_counter() - t0 >= 2e-3


def test_reset_reproduces_the_run(mpc_config, plant_factory) -> None:  # type: ignore[no-untyped-def]
    fw = build_firmware(mpc_config)
    meas_list, vectors = _run(fw, plant_factory(mpc_config.t_s, seed=5), 500, 0)
    fw.reset()
    again = [fw.step(m).vector for m in meas_list]  # type: ignore[union-attr]
    assert again == vectors
    assert len(set(vectors)) > 2


def test_mpc_closed_loop_tracks_and_respects_i_max(mpc_config, plant_factory) -> None:  # type: ignore[no-untyped-def]
    """Short closed loop on the test plant through the first ramp."""
    fw = build_firmware(mpc_config)
    plant = plant_factory(mpc_config.t_s, seed=9)
    errs, peak = [], 0.0
    for _ in range(round(0.06 / mpc_config.t_s)):
        theta_k = plant.x[3]
        cmd = fw.step(plant.measure())
        errs.append(fw.log.theta_ref - theta_k)
        plant.advance(*VOLTS[cmd.vector])  # type: ignore[union-attr]
        peak = max(peak, math.hypot(plant.x[0], plant.x[1]))
    assert plant.x[2] == pytest.approx(200.0, abs=2.0)
    assert np.sqrt(np.mean(np.square(errs))) < 3e-3
    assert peak < mpc_config.i_max + 2.5  # one step of overshoot at most
