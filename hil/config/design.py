"""The controller design step: a parsed :class:`ControllerSpec` and the firmware's motor
model -> :class:`FirmwareConfig` (MPC weights, EKF covariances and FOC gains designed
where the file does not give them; :mod:`firmware_model.design`)."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

from firmware_model import design
from firmware_model import weights as weight_design
from firmware_model.config import (
    ControllerKind,
    EkfTuning,
    FirmwareConfig,
    FocTuning,
    MotorModel,
    MpcWeights,
    SensorModel,
)
from hil.config.controller import EKF_VARIANCES, FOC_GAINS, ControllerSpec, WeightsSpec
from hil.config.section import Section
from hil.errors import ConfigError

if TYPE_CHECKING:
    from hil.config.schema import ScenarioConfig, TimingConfig
    from hil.plant.params import InverterParams, SensorParams


def _weights(w: WeightsSpec, kind: ControllerKind, model: MotorModel, t_s: float,
             source: str) -> MpcWeights:
    """The MPC weights: typed, the paper's, or designed (then checked as typed ones are)."""
    if w.how == "custom":
        return MpcWeights(w1=w.w1, w2=w.w2, w3=w.w3, w4=w.w4)
    if w.how in ("paper_si", "paper_el"):
        reading = (weight_design.WeightReading.SI if w.how == "paper_si"
                   else weight_design.WeightReading.ELECTRICAL)
        paper = weight_design.paper_weights(
            reading, model.p, speed_variant=kind is ControllerKind.MPC_SPEED_P)
        return replace(paper, w3=w.w3, w4=w.w4)
    if kind is ControllerKind.MPC_POSITION:
        designed = weight_design.design_position_weights(
            model, t_s, omega_n=w.omega_n, zeta=w.zeta, w3=w.w3, w4=w.w4)
        origin = f"omega_n = {w.omega_n:g} rad/s (usable 1..{w.usable_hi:.4g})"
    else:
        designed = weight_design.design_speed_weights(model, t_s, omega_c=w.omega_c,
                                                      w3=w.w3, w4=w.w4)
        origin = f"omega_c = {w.omega_c:g} rad/s (usable 1..{w.usable_hi:.4g})"
    check = Section(source, "controller.mpc", {})
    for name in ("w1", "w2"):  # the designed weights obey the typed ones' limits
        check.check_number(f"{name} (designed from {origin})", getattr(designed, name),
                           nonnegative=True)
    return designed


def _ekf(spec: ControllerSpec, model: MotorModel, sensors: SensorModel, u_dc: float,
         source: str) -> EkfTuning:
    """The EKF covariances designed from the sensors, J and T_s; given ones override."""
    check = Section(source, "controller.ekf", {})
    try:
        designed = design.design_ekf(model, spec.t_s, sensors, u_dc=u_dc,
                                     load_settling_s=spec.load_settling_s,
                                     load_quiet_settling_s=spec.load_quiet_settling_s)
    except ValueError as exc:
        raise check.error("load_settling_s", str(exc)) from exc
    given = dict(spec.ekf_given)
    return EkfTuning(
        **{name: given[name] if name in given
           else check.check_number(name, getattr(designed, name), positive=True)
           for name in EKF_VARIANCES},
        j_uncertainty=(designed.j_uncertainty if spec.j_uncertainty is None
                       else spec.j_uncertainty),
        q_t_load_quiet=designed.q_t_load_quiet,
    )


def _foc(spec: ControllerSpec, model: MotorModel, source: str) -> FocTuning:
    """The FOC gains: designed (or the defaults, ``gains = "custom"``); given ones override."""
    start = (design.design_foc(model, spec.pwm_frequency) if spec.foc_designed
             else FocTuning(pwm_frequency=spec.pwm_frequency))
    check = Section(source, "controller.foc", {})
    given = dict(spec.foc_given)
    return FocTuning(pwm_frequency=spec.pwm_frequency, **{
        name: given[name] if name in given
        else check.check_number(name, getattr(start, name), positive=True)
        for name in FOC_GAINS})


def design_firmware(  # noqa: PLR0917
        spec: ControllerSpec, model: MotorModel, inverter: InverterParams,
        sensors: SensorParams, scenario: ScenarioConfig, timing: TimingConfig,
        encoder_offset: float, source: str) -> FirmwareConfig:
    """The firmware's configuration: ``spec`` designed for the believed ``model``.

    Raises
    ------
    ConfigError
        A designed quantity is out of its range, or the firmware rejects the result
        (naming ``source`` and the key).
    """
    sensor_model = SensorModel(adc_lsb=sensors.adc_lsb,
                               encoder_counts=sensors.encoder_counts,
                               current_noise_std=sensors.current_noise_std)
    weights = (None if spec.weights is None
               else _weights(spec.weights, spec.kind, model, spec.t_s, source))
    ekf = _ekf(spec, model, sensor_model, inverter.u_dc, source)
    foc = _foc(spec, model, source)
    try:
        return FirmwareConfig(
            kind=spec.kind, motor=model, sensors=sensor_model,
            t_s=spec.t_s, u_dc=inverter.u_dc, i_max=spec.i_max, weights=weights,
            position_kp=spec.position_kp, ekf=ekf, foc=foc,
            ekf_load_settling_s=spec.load_settling_s,
            encoder_offset=encoder_offset,
            actuation_delay_steps=timing.actuation_delay_steps,
            moves=scenario.moves,
            extra_compute_delay=timing.extra_compute_delay_us * 1e-6,
            quick_stop_alpha=spec.quick_stop_alpha,
        )
    except ValueError as exc:
        raise ConfigError(f"{source}: controller: {exc}") from exc
