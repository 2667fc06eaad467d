"""What the firmware was designed to: gains, weights, loop figures, observer (``--explain``)."""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

from firmware_model import design, load_observer
from firmware_model import weights as weight_design
from firmware_model.config import ControllerKind
from hil.stimuli.model import speed_crossover_hz

if TYPE_CHECKING:
    from hil.config import BenchConfig


def describe_design(config: BenchConfig) -> list[str]:
    """Report lines: the motor the firmware believes, its controller and observer design."""
    fw = config.firmware
    m = fw.motor
    lines = [
        f"firmware's motor: R {m.r_s:g} ohm, L_d {m.l_d:g} H, L_q {m.l_q:g} H, "
        f"psi_p {m.psi_p:.6g} Wb (k_t {m.k_t:.4g} N*m/A), p {m.p}, J {m.j_rotor:g} kg*m^2, "
        f"B {m.b_visc:g} N*m*s/rad; L/R {1e3 * m.l_q / m.r_s:.2f} ms"
    ]
    truth = config.motor
    if (truth.r_s, truth.l_d, truth.l_q, truth.psi_p, truth.p, truth.j_rotor,
            truth.b_visc) != (m.r_s, m.l_d, m.l_q, m.psi_p, m.p, m.j_rotor, m.b_visc):
        lines.append("  ([firmware.motor] differs from the plant's [motor]: model mismatch)")
    if fw.encoder_offset != 0.0:
        lines.append(f"  encoder offset believed: {fw.encoder_offset * m.p * 57.29577951308232:g}"
                     " deg electrical")
    if fw.kind is ControllerKind.FOC:
        d = design.design_foc_loops(m, fw.foc.pwm_frequency)
        g = fw.foc
        lines += [
            f"FOC at {g.pwm_frequency:g} Hz (T_pwm {1e6 / g.pwm_frequency:g} us):",
            f"  current PI K_p {g.current_kp:.4g} V/A, K_i {g.current_ki:.4g} V/(A*s) "
            f"(designed {d.gains.current_kp:.4g}, {d.gains.current_ki:.4g}: technical optimum,"
            f" zero at R/L, bandwidth 1/(2 T_pwm) = {d.current_bandwidth:.0f} rad/s), "
            "decoupling, back-EMF and resistive-drop (R i_q*) feed-forward",
            f"  speed PI K_p {g.speed_kp:.4g} A*s/rad, K_i {g.speed_ki:.4g} A/rad (designed "
            f"{d.gains.speed_kp:.4g}, {d.gains.speed_ki:.4g}: symmetric optimum a = "
            f"{design.SPEED_LOOP_A:g}, T_e = {design.SPEED_DELAY_PERIODS:g} T_pwm, crossover "
            f"{d.speed_crossover:.0f} rad/s, T_i {1e3 * d.speed_integral_time:.2f} ms), "
            "acceleration, friction and load-estimate (T_l_hat / k_t) feed-forward",
            f"  position P K_p {g.position_kp:.4g} 1/s (designed {d.gains.position_kp:.4g} = "
            "1/(2 T_i)), speed feed-forward",
            f"  speed loop crossover: {d.speed_crossover / (2 * math.pi):.1f} Hz by the "
            f"symmetric optimum's 1/(a T_e); {speed_crossover_hz(fw):.1f} Hz with these gains "
            "around the discrete current loop (what `hil response --inject i_q_ref` measures "
            "as the loop's crossover)",
        ]
        dt = 1.0 / fw.foc.pwm_frequency
    else:
        w = fw.weights
        assert w is not None
        lines.append(f"FCS-MPC ({fw.kind.value}) at T_s {fw.t_s * 1e6:g} us: w1 {w.w1:.4g}, "
                     f"w2 {w.w2:.4g}, w3 {w.w3:.4g}, w4 {w.w4:.4g}")
        k_th, k_w = weight_design.equivalent_gains(m, fw.t_s, w)
        if w.w1 > 0.0:
            omega_n, zeta = weight_design.position_loop(m, fw.t_s, w)
            lines.append(f"  linearised position loop: omega_n {omega_n:.1f} rad/s, zeta "
                         f"{zeta:.3f} (K_theta {k_th:.4g} A/rad, K_omega {k_w:.4g} A*s/rad)")
        else:
            pole = weight_design.speed_loop_bandwidth(m, fw.t_s, w)
            lines.append(f"  linearised speed loop: pole {pole:.0f} rad/s (K_omega {k_w:.4g} "
                         f"A*s/rad); P position {fw.position_kp:g} 1/s")
        dt = fw.t_s
    e = fw.ekf
    omega_o = design.load_observer_frequency(m, fw.t_s, e)
    how = (f"designed for load_settling_s = {fw.ekf_load_settling_s * 1e3:g} ms"
           if fw.ekf_load_settling_s is not None else "given")
    lines += [
        f"EKF ({how}; step {dt * 1e6:g} us): load observer omega_o {omega_o:.0f} rad/s",
        f"  per {fw.t_s * 1e6:g} us: q_i {e.q_i:.3g} A^2, q_omega {e.q_omega:.3g} (rad/s)^2, "
        f"q_theta {e.q_theta:.3g} rad^2, q_t_load {e.q_t_load:.3g} (N*m)^2; r_i {e.r_i:.3g} A^2,"
        f" r_theta {e.r_theta:.3g} rad^2",
        f"  j_uncertainty {e.j_uncertainty:g}: load variance + (j_uncertainty J d_alpha)^2 "
        f"at the reference's acceleration steps",
    ]
    if e.q_t_load_quiet > 0.0:
        quiet = dataclasses.replace(e, q_t_load=e.q_t_load_quiet)
        quiet_s = design.KAPPA / design.load_observer_frequency(m, fw.t_s, quiet)
        lines.append(
            f"  two-mode load observer (the firmware's T_l estimate; the MPC predicts with the "
            f"EKF's): quiet q_t_load {e.q_t_load_quiet:.3g} (N*m)^2 (settling "
            f"{quiet_s * 1e3:.3g} ms), a step noticed at {load_observer.DETECT_COUNTS:g} "
            f"count / {load_observer.FIX_SIGMAS:g} sigma, then {load_observer.BACK_S * 1e3:g} ms "
            f"re-run at the EKF's q_t_load")
    return lines
