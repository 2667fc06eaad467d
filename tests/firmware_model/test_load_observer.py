"""The two-mode load observer (firmware_model.load_observer) on its own and in the firmware."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest

from firmware_model import design
from firmware_model import load_observer as lo
from firmware_model.jit import float_buffer, int_buffer
from hil.config import BenchConfig, inline_scenario
from hil.errors import ConfigError
from hil.report.metrics import load_step_settling
from hil.runtime.offline import simulate

if TYPE_CHECKING:
    from firmware_model.config import FirmwareConfig

CONFIGS = Path(__file__).resolve().parents[2] / "bench_configs"
T_STEP = 0.02  # s, the load step of the open-loop rotor
STEP = 0.2  # N*m


def _config(name: str = "paper_mpc_position_designed", **ekf: float) -> BenchConfig:
    path = CONFIGS / f"{name}.toml"
    doc = inline_scenario(tomllib.loads(path.read_text(encoding="utf-8")), path, str(path))
    if ekf:
        doc["controller"].setdefault("ekf", {}).update(ekf)
    return BenchConfig.from_dict(doc, source="test.toml")


def _hunting_rotor(cfg: FirmwareConfig, lost: frozenset[int] = frozenset()
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A rotor with no controller that hunts over ~2 counts (a known 300 Hz torque) and
    takes a 0.2 N*m load step at 20 ms; the observer reads its counts and the torque's
    current (exact: the bench's current noise is another test's). ``lost``: steps whose
    measurement never arrives (the next one then comes that many periods later)."""
    t_s, j, k_t = cfg.t_s, cfg.motor.j_rotor, cfg.motor.k_t
    n = cfg.sensors.encoder_counts
    q = 2.0 * math.pi / n
    back = lo.back_steps(t_s)
    ws = float_buffer(lo.parameters(cfg, cfg.ekf) + [0.0] * (lo.block_size(back) - lo.RING))
    iw = int_buffer([0, 0, 0])
    w_h = 2.0 * math.pi * 300.0
    amp = 2.0 * q * j * w_h * w_h  # N*m: +-2 counts of hunting
    theta, omega = 1000.3 * q, -amp / (j * w_h)  # centred oscillation
    sub = 25
    h = t_s / sub
    steps = round(0.045 / t_s)
    ts, est, true = np.zeros(steps), np.zeros(steps), np.zeros(steps)
    gap = 1
    for k in range(steps):
        t = k * t_s
        load = STEP if t >= T_STEP else 0.0
        i_q = amp * math.sin(w_h * t) / k_t
        count = math.floor(theta / q)
        if k == 0:
            lo.start(ws, iw, 0, 0, count, i_q)
        elif k in lost:
            gap += 1
            est[k] = est[k - 1]
        else:
            est[k] = lo.step(ws, iw, 0, 0, back, count, i_q, gap)
            gap = 1
        ts[k], true[k] = t, load
        for i in range(sub):  # the rotor over the step (semi-implicit Euler, 1 us)
            tt = t + i * h
            omega += h * (amp * math.sin(w_h * tt) - load) / j
            theta += h * omega
    return ts, est, true


def test_quiet_while_the_rotor_hunts_and_settled_within_3_ms_of_the_step() -> None:
    """Before the step the rotor dwells and crosses count edges: the estimate stays
    within 0.002 N*m of zero (measured 0.0005; the EKF alone: ~0.05 N*m std at
    standstill, README). After the 0.2 N*m step it settles (0.5 ms mean inside +-5 %,
    kept 10 ms) within 3 ms (measured 1.75 ms)."""
    cfg = _config().firmware
    t, est, true = _hunting_rotor(cfg)
    before = (t > T_STEP - 0.01) & (t < T_STEP)
    assert float(np.max(np.abs(est[before]))) < 2e-3
    (settling,) = load_step_settling(t, est, true)
    assert settling.settle_s is not None
    assert settling.settle_s <= 3e-3, settling


def test_a_gap_in_the_measurements_is_bridged() -> None:
    """8 measurements (0.2 ms) lost 5 ms before the step: the observer predicts across
    the 9 periods (the torque held) and stays within 0.002 N*m of zero after them
    (measured 0.0005; taking the gap for one period: 0.095), then settles within 3 ms
    of the step."""
    cfg = _config().firmware
    first = round((T_STEP - 5e-3) / cfg.t_s)
    t, est, true = _hunting_rotor(cfg, frozenset(range(first, first + 8)))
    after_gap = (t >= T_STEP - 4.8e-3) & (t < T_STEP)
    assert float(np.max(np.abs(est[after_gap]))) < 2e-3
    (settling,) = load_step_settling(t, est, true)
    assert settling.settle_s is not None
    assert settling.settle_s <= 3e-3, settling


def test_load_observer_leaves_the_control_alone() -> None:
    """The observer only supplies the firmware's load estimate: with it and without it
    (``load_quiet_settling_s = 0``) the paper cycle applies the same vectors and the EKF
    estimates the same angle and speed, bit for bit; only ``t_load_hat`` differs."""
    with_it = simulate(_config())
    without = simulate(_config(load_quiet_settling_s=0.0))
    assert np.array_equal(np.asarray(with_it.plant.vector), np.asarray(without.plant.vector))
    assert np.array_equal(np.asarray(with_it.firmware.theta_hat),
                          np.asarray(without.firmware.theta_hat))
    assert np.array_equal(np.asarray(with_it.firmware.omega_hat),
                          np.asarray(without.firmware.omega_hat))
    assert not np.array_equal(np.asarray(with_it.firmware.t_load_hat),
                              np.asarray(without.firmware.t_load_hat))


def test_designed_quiet_walk_and_its_bounds() -> None:
    """Designed for 8 ms on the MPC configs: q_t_load_quiet = q_t_load (1.5 / 8)^6;
    0 turns it off; FOC has none, and a quiet time not above load_settling_s is refused."""
    fw = _config().firmware
    assert fw.ekf.q_t_load_quiet == pytest.approx(
        fw.ekf.q_t_load * (design.LOAD_SETTLING_S / design.LOAD_QUIET_SETTLING_S) ** 6,
        rel=1e-12)
    assert _config(load_quiet_settling_s=0.0).firmware.ekf.q_t_load_quiet == 0.0
    assert _config("paper_foc").firmware.ekf.q_t_load_quiet == 0.0
    with pytest.raises(ConfigError, match=r"load_quiet_settling_s.*MPC"):
        _config("paper_foc", load_quiet_settling_s=8e-3)
    with pytest.raises(ConfigError, match="must exceed load_settling_s"):
        _config(load_quiet_settling_s=1e-3)
    # the block follows the config: a FOC-free MPC firmware of another step size
    faster = dataclasses.replace(fw, t_s=50e-6)
    assert lo.back_steps(faster.t_s) == 30
