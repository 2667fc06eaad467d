"""Designed defaults in the config: EKF from load_settling_s, FOC gains, [firmware.motor]."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import pytest

from firmware_model import design
from firmware_model.config import ControllerKind
from hil.config import BenchConfig, inline_scenario
from hil.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "bench_configs" / "paper_mpc_position_designed.toml"
FOC = ROOT / "bench_configs" / "paper_foc.toml"


def _doc(path: Path) -> dict[str, Any]:
    # a referenced scenario file is inlined: from_dict below has no config path to resolve it
    return inline_scenario(tomllib.loads(path.read_text(encoding="utf-8")), path, str(path))


def _load(doc: dict[str, Any]) -> BenchConfig:
    return BenchConfig.from_dict(doc, source="test.toml")


def test_minimal_config_needs_only_motor_inverter_and_cycle() -> None:
    doc = _doc(ROOT / "bench_configs" / "small_24v_4pp.toml")
    assert set(doc["controller"]) == {"kind", "i_max"}
    for kind in ControllerKind:
        doc["controller"]["kind"] = kind.value
        cfg = _load(doc)
        fw = cfg.firmware
        assert fw.motor.r_s == cfg.motor.r_s
        assert fw.motor.j_rotor == cfg.motor.j_rotor
        quiet = 0.0 if kind is ControllerKind.FOC else design.LOAD_QUIET_SETTLING_S
        expected = design.design_ekf(fw.motor, fw.t_s, fw.sensors, u_dc=24.0,
                                     load_settling_s=fw.ekf_load_settling_s or 0.0,
                                     load_quiet_settling_s=quiet)
        assert fw.ekf == expected
        assert fw.foc == design.design_foc(fw.motor, 10_000.0)
        if kind is not ControllerKind.FOC:
            assert fw.weights is not None
            assert fw.weights.w1 >= 0.0
    assert cfg.firmware.ekf_load_settling_s == design.LOAD_SETTLING_FOC_S


def test_load_settling_and_absolute_overrides() -> None:
    doc = _doc(PAPER)
    doc["controller"]["ekf"] = {"load_settling_s": 3e-3}
    slow = _load(doc).firmware
    fast = _load(_doc(PAPER)).firmware
    assert fast.ekf_load_settling_s == design.LOAD_SETTLING_S
    # slower settling: q_t_load ~ omega_o^6
    assert slow.ekf.q_t_load == pytest.approx(fast.ekf.q_t_load * (1.5 / 3.0) ** 6)
    doc["controller"]["ekf"] = {"q_t_load": 1e-3, "r_theta": 1e-7}
    mixed = _load(doc).firmware.ekf
    assert (mixed.q_t_load, mixed.r_theta) == (1e-3, 1e-7)
    assert mixed.q_i == fast.ekf.q_i  # the rest stays designed
    doc["controller"]["ekf"] = {"load_settling_s": -1.0}
    with pytest.raises(ConfigError, match=r"controller\.ekf\.load_settling_s: must be > 0"):
        _load(doc)


def test_j_uncertainty_designed_by_default_and_overridable() -> None:
    assert _load(_doc(PAPER)).firmware.ekf.j_uncertainty == design.J_UNCERTAINTY
    doc = _doc(PAPER)
    doc["controller"]["ekf"] = {"j_uncertainty": 0.0}  # J known exactly: the plain filter
    assert _load(doc).firmware.ekf.j_uncertainty == 0.0
    doc["controller"]["ekf"] = {"j_uncertainty": -0.1}
    with pytest.raises(ConfigError, match=r"controller\.ekf\.j_uncertainty: must be >= 0"):
        _load(doc)


def test_foc_gains_designed_by_default_and_explicit_gains_override() -> None:
    doc = _doc(FOC)
    assert doc["controller"]["foc"]["gains"] == "designed"
    cfg = _load(doc).firmware.foc
    assert cfg == design.design_foc(_load(doc).firmware.motor, 10_000.0)
    doc["controller"]["foc"] = {"speed_kp": 5.0, "pwm_frequency": 20_000.0}
    g = _load(doc).firmware.foc
    assert g.speed_kp == 5.0
    assert g.current_kp == pytest.approx(0.33e-3 / (2 / 20_000.0))  # designed for 20 kHz
    doc["controller"]["foc"] = {"gains": "custom"}
    assert _load(doc).firmware.foc.current_kp == 1.65  # the dataclass's paper values
    doc["controller"]["foc"] = {"gains": "tuned"}
    with pytest.raises(ConfigError, match=r"controller\.foc\.gains: must be one of"):
        _load(doc)


def test_firmware_motor_is_what_the_firmware_believes() -> None:
    doc = _doc(PAPER)
    doc["firmware"] = {"motor": {"j_rotor": 7e-4, "r_s": 0.1, "encoder_offset_el_deg": 2.0}}
    cfg = _load(doc)
    assert cfg.motor.j_rotor == 5.88e-4
    assert cfg.motor.r_s == 0.12
    fw = cfg.firmware
    assert (fw.motor.j_rotor, fw.motor.r_s, fw.motor.l_q, fw.motor.p) == (7e-4, 0.1, 0.33e-3, 5)
    assert fw.motor.psi_p == pytest.approx(cfg.motor.psi_p)
    assert fw.encoder_offset == pytest.approx(math.radians(2.0) / 5)
    # the designs use the belief
    assert fw.ekf.q_t_load == pytest.approx(
        _load(_doc(PAPER)).firmware.ekf.q_t_load * (7e-4 / 5.88e-4) ** 2)
    doc["firmware"] = {"motor": {"k_t": 0.08, "l_d": 0.3e-3}}
    fw = _load(doc).firmware
    assert fw.motor.k_t == pytest.approx(0.08)
    assert fw.motor.l_q == 0.3e-3
    doc["firmware"] = {"motor": {"inertia": 1.0}}
    with pytest.raises(ConfigError, match=r"unknown key\(s\): firmware\.motor\.inertia"):
        _load(doc)
    doc["firmware"] = {"brain": {}}
    with pytest.raises(ConfigError, match=r"unknown key\(s\): firmware\.brain"):
        _load(doc)
    doc["firmware"] = {"motor": {"j_rotor": 0.0}}
    with pytest.raises(ConfigError, match=r"firmware\.motor\.j_rotor: must be > 0"):
        _load(doc)
