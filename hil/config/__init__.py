"""Bench configuration: one TOML file -> frozen dataclasses, validated.

The package: :mod:`~hil.config.schema` (the sections' dataclasses),
:mod:`~hil.config.section` (generic TOML validation), :mod:`~hil.config.motor`,
:mod:`~hil.config.scenario` and :mod:`~hil.config.controller` (parsing),
:mod:`~hil.config.design` (the controller design step), :mod:`~hil.config.parse`
(the whole document) and :mod:`~hil.config.bench` (:class:`BenchConfig`).

Sections (all values SI unless the key carries a unit suffix)::

    [motor]      r_s, l_d, l_q, psi_p | k_t, p, j_rotor, b_visc
    [inverter]   u_dc
    [sensors]    current_noise_std, adc_lsb, adc_bits, encoder_counts
    scenario = "scenarios/NAME.toml"   (a scenario file, relative to this config), or
    [scenario]   duration, seed, t_load_initial, load_steps = [[t, T], ...],
                 load_ramps = [[start, end, T], ...], load_table = [[t, T], ...],
                 [[scenario.moves]] start, omega_target, alpha (kind = "velocity", the
                     default) | kind = "position", start, theta_target, omega_max, alpha
                 [[scenario.commands]] at, command = "enable" | "disable" | "quick_stop" |
                     "shutdown" | "fault_reset" (none: enabled at t = 0)
                 (a scenario file holds the same keys at its top level: duration, ...,
                 [[moves]])
    [controller] kind, t_s, i_max, position_kp, quick_stop_alpha,
                 [controller.mpc] weights = "designed" (default) | "paper_si" | "paper_el" |
                     "custom", w1..w4 (custom), omega_n, zeta (designed position, default
                     350 rad/s, 1), omega_c (designed speed, default 2000 rad/s)
                 [controller.ekf] load_settling_s (default 2 ms: covariances designed from
                     the sensors, J and T_s), q_i, q_omega, q_theta, q_t_load, r_i, r_theta
                     (absolute per-step variances: each given one overrides the design),
                     j_uncertainty, load_quiet_settling_s (MPC: the two-mode load
                     observer's quiet settling time, default 8 ms; 0 = the EKF's own load)
                 [controller.foc] gains = "designed" (default) | "custom", pwm_frequency,
                     current_kp, current_ki, speed_kp, speed_ki, position_kp (each given
                     one overrides the designed gain)
    [firmware.motor]  what the firmware believes (default: [motor]): r_s, l_d, l_q,
                 psi_p | k_t, p, j_rotor, b_visc, encoder_offset_el_deg
    [timing]     mode, time_scale, actuation_delay_steps, extra_compute_delay_us,
                 watchdog_ticks, max_latency_p99_us, max_period_error_p99_us,
                 max_deadline_miss_ratio, max_frames_lost, max_frames_corrupt
                 max_latency_p99_period_ratio, max_tracking_ratio, statistics, spin_us
    [bus]        interface, channel, bitrate, fd, data_bitrate, node_id,
                 e2e_key = "per_run" | 0..65535, use_python_can_config,
                 timing = {...}, kwargs = {...}
    [[scenario.faults]] kind, start_s, duration_s, parameters (see hil.faults.schedule)
    [link]       e2e_max_delta_counter, e2e_min_ok_to_valid, max_invalid_measurements,
                 resync_silence_periods
    [safety]     safe_state = "asc" | "freewheel", i_trip, omega_trip,
                 missed_command = "hold" | "zero" | "safe", safe_hold_s,
                 hold_max_ticks
    [dc_link]    the optional DC-link model (absent: an ideal source of u_dc):
                 capacitance, r_source, rectifier, u_trip, u_chopper, r_chopper
    [plant]      integrator = "closed_form" (default: the interval solution where it
                 applies) | "rk4" (RK4 everywhere, the reference path)

The old ``[faults]`` table (``drop_measurement_every``, ``drop_command_every``) is
replaced by the fault schedule; its keys are errors naming the new form.

An unknown key, a wrong type or a non-physical value raises :class:`ConfigError`
naming the file, the key and what is wrong.
"""

from hil.config.bench import BenchConfig
from hil.config.controller import design_input_limits
from hil.config.limits import (
    INT_LIMIT,
    MAGNITUDE_LIMIT,
    MAX_CONFIG_BYTES,
    MAX_STEPS,
    SEED_MAX,
    TIME_SCALE_RANGE,
    TORQUE_LIMIT,
    check_duration,
    check_range,
)
from hil.config.scenario import inline_scenario, load_scenario_file
from hil.config.schema import (
    DEFAULT_MAX_INVALID_MEASUREMENTS,
    PER_RUN,
    BenchMode,
    BusSettings,
    LinkConfig,
    ScenarioCommand,
    ScenarioConfig,
    TimingConfig,
    e2e_key_of,
)

__all__ = [
    "DEFAULT_MAX_INVALID_MEASUREMENTS",
    "INT_LIMIT",
    "MAGNITUDE_LIMIT",
    "MAX_CONFIG_BYTES",
    "MAX_STEPS",
    "PER_RUN",
    "SEED_MAX",
    "TIME_SCALE_RANGE",
    "TORQUE_LIMIT",
    "BenchConfig",
    "BenchMode",
    "BusSettings",
    "LinkConfig",
    "ScenarioCommand",
    "ScenarioConfig",
    "TimingConfig",
    "check_duration",
    "check_range",
    "design_input_limits",
    "e2e_key_of",
    "inline_scenario",
    "load_scenario_file",
]
