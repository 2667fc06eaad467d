"""Bench configuration: one TOML file -> frozen dataclasses, validated.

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
    [bus]        interface, channel, bitrate, fd, data_bitrate, node_id, use_python_can_config,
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

from __future__ import annotations

import enum
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from firmware_model import design
from firmware_model import weights as weight_design
from firmware_model.config import (
    ControllerKind,
    EkfTuning,
    FirmwareConfig,
    FocTuning,
    MotorModel,
    Move,
    MpcWeights,
    PositionMove,
    SensorModel,
)
from firmware_model.drive import DriveCommand
from hil.errors import ConfigError
from hil.faults.schedule import FaultEntry, FaultSchedule, parse_entries
from hil.inputs import MAX_TOML_BYTES, read_toml
from hil.link.sequence import (
    DEFAULT_MAX_DELTA,
    DEFAULT_MIN_OK,
    DEFAULT_RESYNC_SILENCE,
    MAX_DELTA_LIMIT,
)
from hil.plant.params import (
    DcLinkParams,
    Integrator,
    InverterParams,
    LoadProfile,
    MissedCommand,
    PmsmParams,
    SafeState,
    SafetyParams,
    SensorParams,
    table_profile,
)
from hil.stimuli.apply import apply_stimuli
from hil.stimuli.stimulus import Stimulus
from hil.stimuli.stimulus import from_table as stimulus_from_table

MAX_STEPS = 4_000_000
"""Most control steps a run may have (100 s of the paper's 25 µs cycle).

Memory does not grow with the run (traces are streamed to disk in chunks), but the node
files do: about 430 bytes per MPC step (rows, 5 µs samples, firmware record, timing),
so the limit is ~1.7 GB of node files plus the outputs."""

MAX_CONFIG_BYTES = MAX_TOML_BYTES
"""Largest config file read (1 MiB): a bigger one is not a bench config."""

MAGNITUDE_LIMIT = 1e12
"""Every number of a config is finite with ``|x| <= MAGNITUDE_LIMIT`` and, if not 0,
``|x| >= 1 / MAGNITUDE_LIMIT ** 2`` (1e-24): keys without a physical range of their own
still cannot carry 1e300 or 1e-300. Physical parameters have tighter ranges (below)."""

INT_LIMIT = 2**53
"""Largest integer a config key takes without a range of its own."""

SEED_MAX = 2**32 - 1
"""Seeds are 32-bit: the BenchControl frame carries them."""


class BenchMode(enum.Enum):
    """How the plant is paced on the bus."""

    LOCKSTEP = "lockstep"
    """The plant advances one control period per command frame."""
    REALTIME = "realtime"
    """The plant ticks on the wall clock every control_period * time_scale."""


@dataclass(frozen=True, slots=True, kw_only=True)
class ScenarioConfig:
    """The working cycle: duration (s), noise seed, load profile, ramp moves.

    ``source`` is the scenario file it came from (None for an inline ``[scenario]``).
    """

    duration: float
    seed: int
    load: LoadProfile
    moves: tuple[Move | PositionMove, ...]
    commands: tuple[ScenarioCommand, ...] = ()
    """Drive state commands in time order; empty = the drive is enabled at t = 0."""
    faults: FaultSchedule = field(default_factory=FaultSchedule)
    """``[[scenario.faults]]`` (or ``[[faults]]`` in a scenario file): the scenario's own
    fault schedule."""
    source: Path | None = None
    """The scenario file it came from (None: an inline ``[scenario]``)."""
    stimuli: tuple[Stimulus, ...] = ()
    """``[[scenario.stimuli]]`` (or ``[[stimuli]]`` in a scenario file): frequency-response
    stimuli (:mod:`hil.stimuli.stimulus`)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class ScenarioCommand:
    """A drive state command of the scenario: ``command`` at ``at`` (s)."""

    at: float
    command: DriveCommand


@dataclass(frozen=True, slots=True, kw_only=True)
class TimingConfig:
    """Pacing and pass/fail thresholds of a bench run (wall-clock µs where suffixed)."""

    mode: BenchMode = BenchMode.LOCKSTEP
    time_scale: float = 1.0
    actuation_delay_steps: int = 0
    extra_compute_delay_us: float = 0.0
    watchdog_ticks: int = 50
    max_latency_p99_us: float | None = None
    max_period_error_p99_us: float | None = None
    max_deadline_miss_ratio: float = 0.001
    max_frames_lost: int = 0
    max_frames_corrupt: int = 0
    max_latency_p99_period_ratio: float | None = None
    """p99 latency limit as a fraction of the wall period (T * time_scale)."""
    max_tracking_ratio: float | None = None
    """Real time: tracking RMS errors at most this many times the offline twin's."""
    statistics: bool = True
    """Keep the per-cycle timing statistics (off only to measure their cost)."""
    spin_us: float = 300.0
    """Busy-wait margin before each real-time tick, wall µs (the ceiling if adaptive)."""
    adaptive_spin: bool = False
    """Let the spin margin follow the observed oversleep (:class:`hil.timing.pacer.Pacer`)."""
    rt_priority: int = 0
    """Real time: SCHED_FIFO/RR priority of both node loops (1-99; 0 = normal scheduling).
    Applied where permitted, reported in ``timing.json`` ``rt`` where not."""
    rt_policy: str = "fifo"
    """``"fifo"`` or ``"rr"``, with ``rt_priority`` > 0."""
    lock_memory: bool = False
    """Real time: ``mlockall`` in both node processes."""
    plant_cpus: tuple[int, ...] = ()
    """Real time: CPU affinity of the plant process (empty = unchanged)."""
    firmware_cpus: tuple[int, ...] = ()
    """Real time: CPU affinity of the firmware process (empty = unchanged)."""


DEFAULT_MAX_INVALID_MEASUREMENTS = 10
"""Default ``[link] max_invalid_measurements``: 10 control periods (0.25 ms at 25 µs)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class LinkConfig:
    """E2E receiving of every node (``[link]``; see ``hil.link.sequence``).

    ============================  =====  ==============================================
    ``e2e_max_delta_counter``     1      largest counter jump taken as loss (1..7); the
                                         largest gap the firmware's time base bridges
    ``e2e_min_ok_to_valid``       1      frames in a row of a new counter sequence
                                         before the receiver adopts it (>= 1)
    ``max_invalid_measurements``  1      consecutive invalid measurement frames after
                                         which the firmware requests the safe state
                                         (``enable = 0``) and stops commanding (>= 1)
    ``resync_silence_periods``    1      control periods of the receiver's own clock a
                                         stream must have been silent (nothing taken)
                                         before a new counter sequence is adopted; while
                                         it is live, old or forged frames never are
                                         (1..100000, default 10)
    ============================  =====  ==============================================
    """

    e2e_max_delta_counter: int = DEFAULT_MAX_DELTA
    e2e_min_ok_to_valid: int = DEFAULT_MIN_OK
    max_invalid_measurements: int = DEFAULT_MAX_INVALID_MEASUREMENTS
    resync_silence_periods: int = DEFAULT_RESYNC_SILENCE


@dataclass(frozen=True, slots=True, kw_only=True)
class BusSettings:
    """Where the bench's CAN traffic goes (python-can names and options)."""

    interface: str = "auto"
    channel: str | None = None
    bitrate: int | None = 1_000_000
    fd: bool = False
    data_bitrate: int | None = None
    node_id: int = 1
    use_python_can_config: bool = False
    timing: tuple[tuple[str, int], ...] = ()
    """python-can bit timing (``f_clock``, ``brp``, ``tseg1``, ... or ``nom_*``/``data_*``)."""
    kwargs: tuple[tuple[str, str | int | float | bool], ...] = ()
    """Further keyword arguments of the interface's bus class (``--bus-kwargs``)."""
    given: tuple[str, ...] = ()
    """The keys the config file set (the rest are defaults python-can's config may fill)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class BenchConfig:
    """A complete bench configuration (plant, firmware, scenario, timing, bus)."""

    path: Path | None
    name: str
    motor: PmsmParams
    inverter: InverterParams
    sensors: SensorParams
    scenario: ScenarioConfig
    firmware: FirmwareConfig
    timing: TimingConfig
    bus: BusSettings = field(default_factory=BusSettings)
    faults: FaultSchedule = field(default_factory=FaultSchedule)
    """The whole fault schedule: ``[[scenario.faults]]``, then ``--faults FILE``, then
    ``--fault`` (:meth:`with_faults` appends)."""
    link: LinkConfig = field(default_factory=LinkConfig)
    safety: SafetyParams = field(default_factory=SafetyParams)
    """Safe state and trips of the emulated power stage (``[safety]``)."""
    dc_link: DcLinkParams | None = None
    """The DC-link model (``[dc_link]``); None: an ideal source of ``inverter.u_dc``."""
    integrator: Integrator = Integrator.CLOSED_FORM
    """How the plant advances over an interval (``[plant] integrator``: ``"closed_form"``,
    the interval solution where it applies, or ``"rk4"`` everywhere)."""

    @classmethod
    def from_toml(cls, path: str | Path) -> BenchConfig:
        """Load and validate a bench config file.

        Raises
        ------
        ConfigError
            If the file is missing or not TOML, or a key is unknown, mistyped or
            non-physical.
        """
        path = Path(path)
        data = read_toml(path, "config", MAX_CONFIG_BYTES)
        return cls.from_dict(data, source=str(path), path=path)

    @classmethod
    def from_dict(
        cls, data: dict[str, Any], *, source: str = "<config>", path: Path | None = None
    ) -> BenchConfig:
        """Build from a parsed TOML document (``source`` names it in errors)."""
        return _Parser(source).parse(data, path)

    @property
    def control_period(self) -> float:
        """Period of one control step (s)."""
        return self.firmware.control_period

    @property
    def steps(self) -> int:
        """Number of control periods in the scenario."""
        return round(self.scenario.duration / self.control_period)

    def with_duration(self, duration: float) -> BenchConfig:
        """The same config with a shorter or longer scenario (``--duration``).

        Raises
        ------
        ConfigError
            If the duration is not finite, under one control period or over
            :data:`MAX_STEPS` steps.
        """
        check_duration("--duration", duration, self.control_period)
        return replace(self, scenario=replace(self.scenario, duration=float(duration)))

    def with_time_scale(self, time_scale: float) -> BenchConfig:
        """The same config with another real-time scale (wall period = T * time_scale)."""
        check_range("--time-scale", time_scale, TIME_SCALE_RANGE)
        return replace(self, timing=replace(self.timing, time_scale=float(time_scale)))

    def with_faults(self, more: tuple[FaultEntry, ...] | list[FaultEntry]) -> BenchConfig:
        """The same config with ``more`` faults appended to its schedule."""
        return replace(self, faults=self.faults.plus(more))

    def with_scenario(self, path: str | Path) -> BenchConfig:
        """The same config running another scenario file (a path, e.g. from the command
        line; relative to the working directory).

        Raises
        ------
        ConfigError
            The file is missing or invalid (naming it and the key).
        """
        file = Path(path)
        parser = _Parser(str(self.path or self.name))
        _file, data = load_scenario_file(str(file.resolve()), None, f"--scenario {file}")
        scenario = replace(parser._scenario(_Section(str(file), "", data)), source=file)
        # the old scenario's faults go with it; those added on top (--faults, --fault) stay
        added = self.faults.entries[len(self.scenario.faults.entries):]
        firmware, scenario = _with_stimuli(
            replace(self.firmware, moves=scenario.moves, stimuli=()), scenario, str(file))
        return replace(self, scenario=scenario, faults=scenario.faults.plus(added),
                       firmware=firmware)

    def with_rt_priority(self, priority: int) -> BenchConfig:
        """The same config with another real-time priority of the node loops (0-99)."""
        if not 0 <= priority <= 99:
            raise ConfigError(f"rt_priority must be 0..99 (0 = normal scheduling), "
                              f"got {priority!r}")
        return replace(self, timing=replace(self.timing, rt_priority=priority))

    def with_seed(self, seed: object) -> BenchConfig:
        """The same config with another noise seed (0 .. 2**32 - 1)."""
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= SEED_MAX:
            raise ConfigError(f"--seed: must be an integer in 0..{SEED_MAX}, got {seed!r}")
        return replace(self, scenario=replace(self.scenario, seed=seed))


_MISSING = object()

TIME_SCALE_RANGE = (1e-3, 1e5)
TORQUE_LIMIT = 1e4
"""Largest load torque (N*m) a scenario may name."""
"""Real-time scale (wall period / control period): 1e5 makes one 25 µs step 2.5 s."""


def _with_stimuli(firmware: FirmwareConfig, scenario: ScenarioConfig,
                  source: str) -> tuple[FirmwareConfig, ScenarioConfig]:
    """The firmware and scenario with the scenario's stimuli applied (its load profile
    takes a ``t_load`` stimulus; :mod:`hil.stimuli.apply`)."""
    try:
        firmware, load = apply_stimuli(firmware, scenario.load, scenario.stimuli)
    except ValueError as exc:
        raise ConfigError(f"{source}: stimuli: {exc}") from exc
    return firmware, replace(scenario, load=load)


def check_range(name: str, value: float, bounds: tuple[float, float]) -> float:
    """``value`` if it is a finite number within ``bounds`` (inclusive), else ConfigError."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{name}: expected a number, got {value!r}")
    lo, hi = bounds
    if not math.isfinite(value):
        raise ConfigError(f"{name}: must be finite, got {value!r}")
    if not lo <= value <= hi:
        raise ConfigError(f"{name}: must be in {lo:g}..{hi:g}, got {value!r}")
    return float(value)


def check_duration(name: str, duration: float, control_period: float) -> int:
    """The number of control steps of ``duration`` (s); ConfigError unless 1..MAX_STEPS.

    Checked before anything is allocated for the run.
    """
    if isinstance(duration, bool) or not isinstance(duration, int | float):
        raise ConfigError(f"{name}: expected a number of seconds, got {duration!r}")
    if not math.isfinite(duration) or duration <= 0.0:
        raise ConfigError(f"{name}: must be a finite duration > 0 s, got {duration!r}")
    steps = duration / control_period
    if round(steps) < 1:
        raise ConfigError(
            f"{name}: {duration!r} s is less than one control period "
            f"({control_period * 1e6:g} µs)")
    if steps > MAX_STEPS:
        raise ConfigError(
            f"{name}: {duration!r} s needs {steps:.3g} control steps of "
            f"{control_period * 1e6:g} µs, more than the limit of {MAX_STEPS} "
            f"({MAX_STEPS * control_period:g} s; node files ~430 bytes per step)")
    return round(steps)


def _fmt(bound: float | None) -> str:
    if bound is None:
        return ""
    if isinstance(bound, float):
        return f"{bound:g}"
    return str(bound)


def load_scenario_file(name: str, config_path: Path | None,
                       source: str) -> tuple[Path, dict[str, Any]]:
    """Read the scenario file a config names (``scenario = "scenarios/x.toml"``).

    A relative name is resolved against the config file's folder (the working
    directory for a config without a path). Returns the resolved path and its table.

    Raises
    ------
    ConfigError
        Naming the config and the key when the file is missing, unreadable or not TOML.
    """
    if not name.strip():
        raise ConfigError(f"{source}: scenario: expected a scenario file name or a "
                          "[scenario] table, got an empty string")
    file = Path(name)
    if not file.is_absolute() and config_path is not None:
        file = config_path.parent / file
    try:
        data = read_toml(file, "scenario file", MAX_TOML_BYTES)
    except ConfigError as exc:
        raise ConfigError(f"{source}: scenario: {exc}") from None
    return file, data


def design_input_limits(model: MotorModel, t_s: float, i_max: float,
                        counts: int) -> tuple[float, float]:
    """Upper limits (rad/s) of a designed loop's frequency: (Nyquist, i_max).

    * a tenth of the Nyquist rate of ``t_s`` (``0.1 pi / t_s``): a discrete loop faster
      than that is no longer the linear loop it was designed as;
    * the position loop whose current for one encoder count of error,
      ``K_theta * 2 pi / counts`` with ``K_theta = omega_n^2 J / k_t``, reaches ``i_max``:
      beyond it the quantisation alone saturates the current.

    Examples
    --------
    The paper drive: 12 566 rad/s and ~7 050 rad/s.

    >>> from firmware_model.config import MotorModel
    >>> m = MotorModel(r_s=0.12, l_d=3.3e-4, l_q=3.3e-4, psi_p=0.07 / 7.5, p=5,
    ...                j_rotor=5.88e-4, b_visc=1e-4)
    >>> [round(x) for x in design_input_limits(m, 25e-6, 40.0, 65536)]
    [12566, 7048]
    """
    nyquist = 0.1 * math.pi / t_s
    follow = math.sqrt(i_max * model.k_t * counts / (2.0 * math.pi * model.j_rotor))
    return nyquist, follow


def inline_scenario(data: dict[str, Any], config_path: Path | None,
                    source: str) -> dict[str, Any]:
    """The same config document with a referenced scenario file inlined as ``[scenario]``.

    For tools that edit the parsed document key by key (``hil sweep --grid
    scenario.seed=...``); a document with an inline ``[scenario]`` is returned as is.
    """
    ref = data.get("scenario")
    if not isinstance(ref, str):
        return data
    _file, table = load_scenario_file(ref, config_path, source)
    return {**data, "scenario": table}


class _Section:
    """Typed, validated access to one TOML table; leftover keys are errors."""

    def __init__(self, source: str, name: str, data: object) -> None:
        self.source = source
        self.name = name
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: [{name}] must be a table, got {type(data).__name__}")
        self.data: dict[str, Any] = dict(data)

    def _key(self, key: str) -> str:
        return f"{self.name}.{key}" if self.name else key

    def error(self, key: str, message: str) -> ConfigError:
        return ConfigError(f"{self.source}: {self._key(key)}: {message}")

    def number(
        self,
        key: str,
        default: object = _MISSING,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        optional: bool = False,
        lo: float | None = None,
        hi: float | None = None,
    ) -> Any:
        """A finite float; ``lo``/``hi`` give its physical range (inclusive).

        Every number also obeys :data:`MAGNITUDE_LIMIT` (no 1e300, no 1e-300).
        """
        value = self.data.pop(key, default)
        if value is _MISSING:
            raise self.error(key, "missing (required)")
        if value is None and optional:
            return None
        return self.check_number(key, value, positive=positive, nonnegative=nonnegative,
                                 lo=lo, hi=hi)

    def check_number(self, key: str, value: object, *, positive: bool = False,
                     nonnegative: bool = False, lo: float | None = None,
                     hi: float | None = None) -> float:
        """Validate one number (type, finiteness, magnitude, sign, range) of ``key``."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"expected a number, got {value!r}")
        try:
            value = float(value)
        except OverflowError:
            raise self.error(key, f"must be finite, got {value!r}") from None
        if not math.isfinite(value):
            raise self.error(key, f"must be finite, got {value!r}")
        if positive and not value > 0.0:
            raise self.error(key, f"must be > 0, got {value!r}")
        if nonnegative and value < 0.0:
            raise self.error(key, f"must be >= 0, got {value!r}")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise self.error(key, f"must be in {_fmt(lo)}..{_fmt(hi)}, got {value!r}")
        size = abs(value)
        if size > MAGNITUDE_LIMIT or (0.0 < size < 1.0 / MAGNITUDE_LIMIT**2):
            raise self.error(key, f"{value!r} is outside the range any bench quantity has "
                             f"(|x| <= {MAGNITUDE_LIMIT:g} and 0 or >= "
                             f"{1.0 / MAGNITUDE_LIMIT**2:g})")
        return value

    def integer(self, key: str, default: object = _MISSING, *, lo: int | None = None,
                hi: int | None = None) -> int:
        value = self.data.pop(key, default)
        if value is _MISSING:
            raise self.error(key, "missing (required)")
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"expected an integer, got {value!r}")
        if hi is None and abs(value) > INT_LIMIT:
            raise self.error(key, f"must be at most {INT_LIMIT} in size, got {value!r}")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise self.error(key, f"must be in {_fmt(lo)}..{_fmt(hi)}, got {value!r}")
        return value

    def string(self, key: str, default: object = _MISSING, *,
               choices: tuple[str, ...] | None = None, optional: bool = False) -> Any:
        value = self.data.pop(key, default)
        if value is _MISSING:
            raise self.error(key, "missing (required)")
        if value is None and optional:
            return None
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {value!r}")
        if choices is not None and value not in choices:
            raise self.error(key, f"must be one of {', '.join(choices)}; got {value!r}")
        return value

    def boolean(self, key: str, default: object = _MISSING) -> bool:
        value = self.data.pop(key, default)
        if value is _MISSING:
            raise self.error(key, "missing (required)")
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {value!r}")
        return value

    def sub(self, key: str) -> _Section:
        return _Section(self.source, self._key(key), self.data.pop(key, {}))

    def raw(self, key: str, default: object = _MISSING) -> Any:
        value = self.data.pop(key, default)
        if value is _MISSING:
            raise self.error(key, "missing (required)")
        return value

    def done(self) -> None:
        if self.data:
            unknown = ", ".join(sorted(self._key(k) for k in self.data))
            raise ConfigError(f"{self.source}: unknown key(s): {unknown}")


def _load_rows(s: _Section, key: str, columns: tuple[str, ...]) -> list[tuple[float, ...]]:
    """A list of ``[time_s, ..., torque_nm]`` rows of the load profile: each a number in its
    range (times 0..1e6 s, torques within :data:`TORQUE_LIMIT`)."""
    raw = s.raw(key, [])
    shape = "[" + ", ".join(columns) + "]"
    if not isinstance(raw, list):
        raise s.error(key, f"expected a list of {shape} rows")
    rows: list[tuple[float, ...]] = []
    for i, row in enumerate(raw):
        ok = (isinstance(row, list) and len(row) == len(columns)
              and all(isinstance(v, int | float) and not isinstance(v, bool) for v in row))
        if not ok:
            raise s.error(f"{key}[{i}]", f"expected {shape}, got {row!r}")
        rows.append(tuple(
            s.check_number(f"{key}[{i}][{j}]", v, lo=0.0, hi=1e6) if name.endswith("_s")
            else s.check_number(f"{key}[{i}][{j}]", v, lo=-TORQUE_LIMIT, hi=TORQUE_LIMIT)
            for j, (name, v) in enumerate(zip(columns, row, strict=True))))
    return rows


class _Parser:
    def __init__(self, source: str) -> None:
        self.source = source

    def parse(self, data: dict[str, Any], path: Path | None) -> BenchConfig:
        root = _Section(self.source, "config", data)
        root.name = ""
        name = root.string("name", path.stem if path is not None else "bench")
        motor = self._motor(_Section(self.source, "motor", root.raw("motor")))
        inverter_s = _Section(self.source, "inverter", root.raw("inverter", {}))
        inverter = InverterParams(
            u_dc=inverter_s.number("u_dc", 48.0, positive=True, lo=0.1, hi=1e4))
        inverter_s.done()
        sensors = self._sensors(_Section(self.source, "sensors", root.raw("sensors", {})))
        scenario = self._scenario_entry(root.raw("scenario"), path)
        timing = self._timing(_Section(self.source, "timing", root.raw("timing", {})))
        bus = self._bus(_Section(self.source, "bus", root.raw("bus", {})))
        old = root.raw("faults", None)
        if old is not None:
            keys = ", ".join(sorted(old)) if isinstance(old, dict) else "faults"
            raise ConfigError(
                f"{self.source}: [faults] ({keys}) is replaced by the fault schedule: write "
                '[[scenario.faults]] kind = "drop", start_s = 0.0, every = 25, '
                'target = "measurement" (or "command"), or pass --fault '
                "drop@0:every=25,target=measurement / --faults FILE")
        link_s = _Section(self.source, "link", root.raw("link", {}))
        link = LinkConfig(
            e2e_max_delta_counter=link_s.integer("e2e_max_delta_counter", DEFAULT_MAX_DELTA,
                                                 lo=1, hi=MAX_DELTA_LIMIT),
            e2e_min_ok_to_valid=link_s.integer("e2e_min_ok_to_valid", DEFAULT_MIN_OK,
                                               lo=1, hi=255),
            max_invalid_measurements=link_s.integer(
                "max_invalid_measurements", DEFAULT_MAX_INVALID_MEASUREMENTS, lo=1,
                hi=1_000_000),
            resync_silence_periods=link_s.integer(
                "resync_silence_periods", DEFAULT_RESYNC_SILENCE, lo=1, hi=100_000),
        )
        link_s.done()
        safety = self._safety(_Section(self.source, "safety", root.raw("safety", {})),
                              motor, inverter, sensors)
        dc_raw = root.raw("dc_link", None)
        dc_link = (None if dc_raw is None
                   else self._dc_link(_Section(self.source, "dc_link", dc_raw), inverter))
        plant_s = _Section(self.source, "plant", root.raw("plant", {}))
        integrator = Integrator(plant_s.string(
            "integrator", Integrator.CLOSED_FORM.value,
            choices=tuple(kind.value for kind in Integrator)))
        plant_s.done()
        believed, encoder_offset = self._firmware_motor(
            _Section(self.source, "firmware", root.raw("firmware", {})), motor)
        firmware = self._controller(
            _Section(self.source, "controller", root.raw("controller")),
            believed, inverter, sensors, scenario, timing, encoder_offset,
        )
        # the drive's own power stage: what it applies when no fresh command came
        firmware = replace(firmware,
                           missed_holds=safety.missed_command is MissedCommand.HOLD)
        firmware, scenario = _with_stimuli(firmware, scenario, self.source)
        if root.data:
            unknown = ", ".join(sorted(root.data))
            raise ConfigError(f"{self.source}: unknown top-level key(s)/section(s): {unknown}")
        check_duration(f"{self.source}: scenario.duration", scenario.duration,
                       firmware.control_period)
        return BenchConfig(path=path, name=name, motor=motor, inverter=inverter,
                           sensors=sensors, scenario=scenario, firmware=firmware,
                           timing=timing, bus=bus, faults=scenario.faults, safety=safety,
                           link=link, dc_link=dc_link, integrator=integrator)

    def _motor(self, s: _Section) -> PmsmParams:
        p = s.integer("p", lo=1, hi=100)
        psi_p = s.number("psi_p", None, optional=True, positive=True, lo=1e-6, hi=10.0)
        k_t = s.number("k_t", None, optional=True, positive=True, lo=1e-5, hi=1e3)
        if (psi_p is None) == (k_t is None):
            raise s.error("psi_p", "give exactly one of psi_p (Wb) and k_t (N*m/A)")
        if psi_p is None:
            psi_p = k_t / (1.5 * p)
        l_d = s.number("l_d", positive=True, lo=1e-8, hi=10.0)
        motor = PmsmParams(
            r_s=s.number("r_s", positive=True, lo=1e-6, hi=1e3),
            l_d=l_d,
            l_q=s.number("l_q", l_d, positive=True, lo=1e-8, hi=10.0),
            psi_p=psi_p,
            p=p,
            j_rotor=s.number("j_rotor", positive=True, lo=1e-9, hi=1e3),
            b_visc=s.number("b_visc", 0.0, lo=0.0, hi=1e3),
        )
        s.done()
        return motor

    def _dc_link(self, s: _Section, inverter: InverterParams) -> DcLinkParams:
        """``[dc_link]`` (:class:`DcLinkParams`): trip and chopper above the supply
        ``inverter.u_dc``; a chopper needs its resistor, and below the trip."""
        u_s = inverter.u_dc
        capacitance = s.number("capacitance", positive=True, lo=1e-9, hi=10.0)
        r_source = s.number("r_source", positive=True, lo=1e-6, hi=1e6)
        rectifier = s.boolean("rectifier", True)
        u_trip = s.number("u_trip", None, optional=True, positive=True, hi=1e5)
        u_chopper = s.number("u_chopper", None, optional=True, positive=True, hi=1e5)
        r_chopper = s.number("r_chopper", None, optional=True, positive=True, lo=1e-6, hi=1e6)
        if u_trip is not None and not u_trip > u_s:
            raise s.error("u_trip", f"must be above the supply [inverter] u_dc = {u_s:g} V, "
                          f"got {u_trip!r}")
        if u_chopper is not None:
            if not u_chopper > u_s:
                raise s.error("u_chopper", f"must be above the supply [inverter] u_dc = "
                              f"{u_s:g} V, got {u_chopper!r}")
            if u_trip is not None and not u_chopper < u_trip:
                raise s.error("u_chopper", f"must be below u_trip = {u_trip:g} V, got "
                              f"{u_chopper!r}")
            if r_chopper is None:
                raise s.error("r_chopper", "missing: the brake chopper (u_chopper) needs its "
                              "resistor")
        elif r_chopper is not None:
            raise s.error("r_chopper", "given without u_chopper (the chopper's threshold)")
        s.done()
        return DcLinkParams(
            capacitance=capacitance, r_source=r_source, rectifier=rectifier,
            u_trip=math.inf if u_trip is None else u_trip,
            u_chopper=math.inf if u_chopper is None else u_chopper,
            r_chopper=math.inf if r_chopper is None else r_chopper)

    def _safety(self, s: _Section, motor: PmsmParams, inverter: InverterParams,
                sensors: SensorParams) -> SafetyParams:
        """``[safety]``; defaults: trip at 90 % of the ADC's full scale and at the speed whose
        line back-EMF amplitude equals u_dc (see :class:`SafetyParams`)."""
        i_full_scale = sensors.adc_lsb * (1 << (sensors.adc_bits - 1))
        omega_emf = inverter.u_dc / (math.sqrt(3.0) * motor.p * motor.psi_p)
        safety = SafetyParams(
            safe_state=SafeState(s.string("safe_state", "asc",
                                          choices=tuple(m.value for m in SafeState))),
            i_trip=s.number("i_trip", 0.9 * i_full_scale, positive=True),
            omega_trip=s.number("omega_trip", omega_emf, positive=True),
            missed_command=MissedCommand(s.string(
                "missed_command", "zero", choices=tuple(m.value for m in MissedCommand))),
            safe_hold_s=s.number("safe_hold_s", 0.005, nonnegative=True),
            hold_max_ticks=s.integer("hold_max_ticks", 1, lo=1, hi=1_000_000),
        )
        s.done()
        return safety

    def _firmware_motor(self, s: _Section, truth: PmsmParams) -> tuple[MotorModel, float]:
        """``[firmware.motor]``: what the firmware believes (default: the plant's truth).

        Returns the firmware's motor model and its encoder offset, mechanical rad.
        """
        m = s.sub("motor")
        s.done()
        p = m.integer("p", truth.p, lo=1, hi=100)
        psi_p = m.number("psi_p", None, positive=True, optional=True, lo=1e-6, hi=10.0)
        k_t = m.number("k_t", None, positive=True, optional=True, lo=1e-5, hi=1e3)
        if psi_p is not None and k_t is not None:
            raise m.error("psi_p", "give at most one of psi_p (Wb) and k_t (N*m/A)")
        if psi_p is None:
            psi_p = k_t / (1.5 * p) if k_t is not None else truth.psi_p
        l_d_given = "l_d" in m.data  # as in [motor]: l_q defaults to l_d when l_d is given
        l_d = m.number("l_d", truth.l_d, positive=True, lo=1e-8, hi=10.0)
        model = MotorModel(
            r_s=m.number("r_s", truth.r_s, positive=True, lo=1e-6, hi=1e3), l_d=l_d,
            l_q=m.number("l_q", l_d if l_d_given else truth.l_q, positive=True, lo=1e-8,
                         hi=10.0),
            psi_p=psi_p, p=p, j_rotor=m.number("j_rotor", truth.j_rotor, positive=True, lo=1e-9,
                                           hi=1e3),
            b_visc=m.number("b_visc", truth.b_visc, lo=0.0, hi=1e3))
        offset_el_deg = m.number("encoder_offset_el_deg", 0.0)
        m.done()
        return model, math.radians(offset_el_deg) / p

    def _sensors(self, s: _Section) -> SensorParams:
        sensors = SensorParams(
            current_noise_std=s.number("current_noise_std", 0.05, lo=0.0, hi=1e3),
            adc_lsb=s.number("adc_lsb", 1.0 / 32.0, positive=True, lo=1e-6, hi=100.0),
            adc_bits=s.integer("adc_bits", 12, lo=2, hi=16),
            encoder_counts=s.integer("encoder_counts", 65536, lo=4, hi=65536),
        )
        s.done()
        return sensors

    def _scenario_entry(self, raw: object, path: Path | None) -> ScenarioConfig:
        """``scenario = "file.toml"`` (relative to the config) or an inline ``[scenario]``."""
        if not isinstance(raw, str):
            return self._scenario(_Section(self.source, "scenario", raw))
        file, data = load_scenario_file(raw, path, self.source)
        return replace(self._scenario(_Section(str(file), "", data)), source=file)

    def _scenario(self, s: _Section) -> ScenarioConfig:
        duration = s.number("duration", positive=True)
        seed = s.integer("seed", 1, lo=0, hi=SEED_MAX)
        t0 = s.number("t_load_initial", 0.0, lo=-TORQUE_LIMIT, hi=TORQUE_LIMIT)
        has_table = "load_table" in s.data
        steps = [(a, b) for a, b in _load_rows(s, "load_steps", ("time_s", "torque_nm"))]
        ramps = [(a, b, c) for a, b, c in _load_rows(s, "load_ramps",
                                                     ("start_s", "end_s", "torque_nm"))]
        table = [(a, b) for a, b in _load_rows(s, "load_table", ("time_s", "torque_nm"))]
        key = "load_table" if has_table else ("load_ramps" if ramps else "load_steps")
        if has_table and (steps or ramps):
            raise s.error("load_table", "a table is the whole profile: give load_table, or "
                          "load_steps / load_ramps, not both")
        try:
            load = (table_profile(t0, tuple(table)) if has_table
                    else LoadProfile(t_load_initial=t0, steps=tuple(steps), ramps=tuple(ramps)))
        except ValueError as exc:
            raise s.error(key, str(exc)) from exc
        moves_raw = s.raw("moves", [])
        if not isinstance(moves_raw, list):
            raise s.error("moves", f"expected an array of tables [[{s._key('moves')}]]")
        moves: list[Move | PositionMove] = []
        for i, item in enumerate(moves_raw):
            m = _Section(s.source, s._key(f"moves[{i}]"), item)
            kind = m.string("kind", "velocity", choices=("velocity", "position"))
            try:
                if kind == "velocity":
                    moves.append(Move(start=m.number("start", lo=0.0, hi=1e6),
                                      omega_target=m.number("omega_target", lo=-1e5, hi=1e5),
                                      alpha=m.number("alpha", positive=True, hi=1e9)))
                else:
                    moves.append(PositionMove(
                        start=m.number("start", lo=0.0, hi=1e6),
                        theta_target=m.number("theta_target", lo=-1e6, hi=1e6),
                        omega_max=m.number("omega_max", positive=True, hi=1e5),
                        alpha=m.number("alpha", positive=True, hi=1e9)))
            except ValueError as exc:
                raise ConfigError(f"{s.source}: {m.name}: {exc}") from exc
            m.done()
        commands_raw = s.raw("commands", [])
        if not isinstance(commands_raw, list):
            raise s.error("commands", f"expected an array of tables [[{s._key('commands')}]]")
        commands: list[ScenarioCommand] = []
        names = {c.name.lower(): c for c in DriveCommand if c is not DriveCommand.NOP}
        for i, item in enumerate(commands_raw):
            c = _Section(s.source, s._key(f"commands[{i}]"), item)
            commands.append(ScenarioCommand(
                at=c.number("at", lo=0.0, hi=1e6),
                command=names[c.string("command", choices=tuple(names))]))
            c.done()
        if [c.at for c in commands] != sorted(c.at for c in commands):
            raise s.error("commands", "commands must be in increasing time order")
        starts = [m.start for m in moves]
        if starts != sorted(starts):
            raise s.error("moves", "moves must be in increasing start order")
        faults = FaultSchedule(parse_entries(s.raw("faults", []),
                                             f"{s.source}: {s._key('faults')}"))
        stimuli_raw = s.raw("stimuli", [])
        if not isinstance(stimuli_raw, list):
            raise s.error("stimuli", f"expected an array of tables [[{s._key('stimuli')}]]")
        stimuli: list[Stimulus] = []
        for i, item in enumerate(stimuli_raw):
            if not isinstance(item, dict):
                raise s.error(f"stimuli[{i}]", "expected a table")
            try:
                stimuli.append(stimulus_from_table(item))
            except ValueError as exc:
                raise s.error(f"stimuli[{i}]", str(exc)) from exc
        s.done()
        return ScenarioConfig(duration=duration, seed=seed, load=load, moves=tuple(moves),
                              commands=tuple(commands), faults=faults, stimuli=tuple(stimuli))

    def _timing(self, s: _Section) -> TimingConfig:
        mode = s.string("mode", "lockstep", choices=tuple(m.value for m in BenchMode))
        timing = TimingConfig(
            mode=BenchMode(mode),
            time_scale=s.number("time_scale", 1.0, lo=TIME_SCALE_RANGE[0], hi=TIME_SCALE_RANGE[1]),
            actuation_delay_steps=s.integer("actuation_delay_steps", 0, lo=0, hi=1),
            extra_compute_delay_us=s.number("extra_compute_delay_us", 0.0, lo=0.0, hi=1e6),
            watchdog_ticks=s.integer("watchdog_ticks", 50, lo=1, hi=1_000_000),
            max_latency_p99_us=s.number("max_latency_p99_us", None, positive=True,
                                        optional=True),
            max_period_error_p99_us=s.number("max_period_error_p99_us", None, positive=True,
                                             optional=True),
            max_deadline_miss_ratio=s.number("max_deadline_miss_ratio", 0.001,
                                             nonnegative=True),
            max_frames_lost=s.integer("max_frames_lost", 0, lo=0),
            max_frames_corrupt=s.integer("max_frames_corrupt", 0, lo=0),
            max_latency_p99_period_ratio=s.number("max_latency_p99_period_ratio", None,
                                                  positive=True, optional=True),
            max_tracking_ratio=s.number("max_tracking_ratio", None, positive=True,
                                        optional=True),
            statistics=s.boolean("statistics", True),
            spin_us=s.number("spin_us", 300.0, lo=0.0, hi=1e6),
            adaptive_spin=s.boolean("adaptive_spin", False),
            rt_priority=s.integer("rt_priority", 0, lo=0, hi=99),
            rt_policy=s.string("rt_policy", "fifo", choices=("fifo", "rr")),
            lock_memory=s.boolean("lock_memory", False),
            plant_cpus=self._cpus(s, "plant_cpus"),
            firmware_cpus=self._cpus(s, "firmware_cpus"),
        )
        s.done()
        return timing

    @staticmethod
    def _cpus(s: _Section, key: str) -> tuple[int, ...]:
        raw = s.raw(key, [])
        if not isinstance(raw, list) or not all(
                isinstance(c, int) and not isinstance(c, bool) and c >= 0 for c in raw):
            raise s.error(key, f"must be a list of CPU ids >= 0, got {raw!r}")
        available = os.cpu_count() or 1
        if any(c >= available for c in raw):
            raise s.error(key, f"CPU ids must be < {available} (this machine's CPUs), "
                          f"got {raw!r}")
        return tuple(raw)

    def _bus(self, s: _Section) -> BusSettings:
        given = tuple(sorted(s.data))
        timing = s.data.pop("timing", {})
        extra = s.data.pop("kwargs", {})
        if not isinstance(timing, dict) or not all(
                isinstance(v, int) and not isinstance(v, bool) for v in timing.values()):
            raise s.error("timing", "expected a table of integers (f_clock, brp, tseg1, ...)")
        if not isinstance(extra, dict) or not all(
                isinstance(v, str | int | float | bool) for v in extra.values()):
            raise s.error("kwargs", "expected a table of strings, numbers or booleans")
        bitrate = s.data.pop("bitrate", 1_000_000)
        if bitrate is not None and (isinstance(bitrate, bool) or not isinstance(bitrate, int)
                                    or bitrate <= 0):
            raise s.error("bitrate", f"expected a positive integer (bit/s), got {bitrate!r}")
        data_bitrate = s.data.pop("data_bitrate", None)
        if data_bitrate is not None and (isinstance(data_bitrate, bool)
                                         or not isinstance(data_bitrate, int)
                                         or data_bitrate <= 0):
            raise s.error("data_bitrate",
                          f"expected a positive integer (bit/s), got {data_bitrate!r}")
        bus = BusSettings(
            interface=s.string("interface", "auto"),
            channel=s.string("channel", None, optional=True),
            bitrate=bitrate,
            fd=s.boolean("fd", False),
            data_bitrate=data_bitrate,
            node_id=s.integer("node_id", 1, lo=0, hi=63),
            use_python_can_config=s.boolean("use_python_can_config", False),
            timing=tuple(sorted(timing.items())),
            kwargs=tuple(sorted(extra.items())),
            given=given,
        )
        s.done()
        return bus

    def _controller(  # noqa: PLR0917
            self, s: _Section, model: MotorModel, inverter: InverterParams,
            sensors: SensorParams, scenario: ScenarioConfig,
            timing: TimingConfig, encoder_offset: float) -> FirmwareConfig:
        kind_name = s.string("kind", choices=tuple(k.value for k in ControllerKind))
        kind = ControllerKind(kind_name)
        t_s = s.number("t_s", 25e-6, positive=True, lo=1e-7, hi=1.0)
        i_max = s.number("i_max", 40.0, positive=True, lo=1e-3, hi=1e5)
        position_kp = s.number("position_kp", 100.0, lo=0.0, hi=1e7)
        quick_stop_alpha = s.number("quick_stop_alpha", 4500.0, positive=True, hi=1e9)
        mpc = s.sub("mpc")
        weights: MpcWeights | None = None
        if kind is not ControllerKind.FOC:
            weights = self._weights(mpc, kind, model, t_s, i_max, sensors.encoder_counts)
        mpc.done()
        sensor_model = SensorModel(adc_lsb=sensors.adc_lsb,
                                   encoder_counts=sensors.encoder_counts,
                                   current_noise_std=sensors.current_noise_std)
        ekf_s = s.sub("ekf")
        load_settling_s = ekf_s.number(
            "load_settling_s",
            design.LOAD_SETTLING_FOC_S if kind is ControllerKind.FOC else design.LOAD_SETTLING_S,
            positive=True)
        quiet_default = 0.0 if kind is ControllerKind.FOC else design.LOAD_QUIET_SETTLING_S
        load_quiet_settling_s = ekf_s.number("load_quiet_settling_s", quiet_default,
                                             nonnegative=True, hi=10.0)
        if kind is ControllerKind.FOC and load_quiet_settling_s > 0.0:
            raise ekf_s.error("load_quiet_settling_s",
                              "the two-mode load observer is the MPC firmware's (FOC: 0)")
        if 0.0 < load_quiet_settling_s <= load_settling_s:
            raise ekf_s.error("load_quiet_settling_s",
                              f"must exceed load_settling_s ({load_settling_s:g} s), or be 0")
        try:
            designed = design.design_ekf(model, t_s, sensor_model, u_dc=inverter.u_dc,
                                         load_settling_s=load_settling_s,
                                         load_quiet_settling_s=load_quiet_settling_s)
        except ValueError as exc:
            raise ekf_s.error("load_settling_s", str(exc)) from exc
        ekf = EkfTuning(  # absolute variances given in the file override the design
            **{name: ekf_s.number(name, getattr(designed, name), positive=True)
               for name in ("q_i", "q_omega", "q_theta", "q_t_load", "r_i", "r_theta")},
            j_uncertainty=ekf_s.number("j_uncertainty", designed.j_uncertainty,
                                       nonnegative=True, hi=10.0),
            q_t_load_quiet=designed.q_t_load_quiet,
        )
        ekf_s.done()
        foc_s = s.sub("foc")
        gains_how = foc_s.string("gains", "designed", choices=("designed", "custom"))
        pwm_frequency = foc_s.number("pwm_frequency", 10_000.0, positive=True, lo=10.0, hi=1e6)
        fdef = (design.design_foc(model, pwm_frequency) if gains_how == "designed"
                else FocTuning(pwm_frequency=pwm_frequency))
        foc = FocTuning(pwm_frequency=pwm_frequency, **{  # explicit gains override
            name: foc_s.number(name, getattr(fdef, name), positive=True)
            for name in ("current_kp", "current_ki", "speed_kp", "speed_ki", "position_kp")
        })
        foc_s.done()
        s.done()
        try:
            return FirmwareConfig(
                kind=kind, motor=model, sensors=sensor_model,
                t_s=t_s, u_dc=inverter.u_dc, i_max=i_max, weights=weights,
                position_kp=position_kp, ekf=ekf, foc=foc, ekf_load_settling_s=load_settling_s,
                encoder_offset=encoder_offset,
                actuation_delay_steps=timing.actuation_delay_steps,
                moves=scenario.moves,
                extra_compute_delay=timing.extra_compute_delay_us * 1e-6,
                quick_stop_alpha=quick_stop_alpha,
            )
        except ValueError as exc:
            raise ConfigError(f"{self.source}: controller: {exc}") from exc

    def _weights(self, s: _Section, kind: ControllerKind, model: MotorModel,  # noqa: PLR0917
                 t_s: float, i_max: float, counts: int) -> MpcWeights:
        """``[controller.mpc]`` weights: typed, the paper's, or designed from a loop whose
        design inputs have physical ranges (:func:`design_input_limits`); designed weights
        are then checked as typed ones are."""
        how = s.string("weights", "designed",
                       choices=("paper_si", "paper_el", "designed", "custom"))
        w3 = s.number("w3", 5e-6, positive=True)
        w4 = s.number("w4", 3e-6, nonnegative=True)
        if how == "custom":
            w1 = s.number("w1", 0.0 if kind is ControllerKind.MPC_SPEED_P else _MISSING,
                          nonnegative=True)
            return MpcWeights(w1=w1, w2=s.number("w2", nonnegative=True), w3=w3, w4=w4)
        if how in ("paper_si", "paper_el"):
            reading = (weight_design.WeightReading.SI if how == "paper_si"
                       else weight_design.WeightReading.ELECTRICAL)
            w = weight_design.paper_weights(
                reading, model.p, speed_variant=kind is ControllerKind.MPC_SPEED_P)
            return replace(w, w3=w3, w4=w4)
        nyquist_hi, follow_hi = design_input_limits(model, t_s, i_max, counts)
        if kind is ControllerKind.MPC_POSITION:
            hi = min(nyquist_hi, follow_hi)
            omega_n = s.number("omega_n", weight_design.OMEGA_N, positive=True, lo=1.0, hi=hi)
            designed = weight_design.design_position_weights(
                model, t_s, omega_n=omega_n,
                zeta=s.number("zeta", weight_design.ZETA, positive=True, lo=0.05, hi=20.0),
                w3=w3, w4=w4)
            source = f"omega_n = {omega_n:g} rad/s (usable 1..{hi:.4g})"
        else:
            omega_c = s.number("omega_c", weight_design.OMEGA_C, positive=True, lo=1.0,
                               hi=nyquist_hi)
            designed = weight_design.design_speed_weights(model, t_s, omega_c=omega_c,
                                                          w3=w3, w4=w4)
            source = f"omega_c = {omega_c:g} rad/s (usable 1..{nyquist_hi:.4g})"
        for name in ("w1", "w2"):  # the designed weights obey the typed ones' limits
            s.check_number(f"{name} (designed from {source})", getattr(designed, name),
                           nonnegative=True)
        return designed
