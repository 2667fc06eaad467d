"""A complete bench configuration: :class:`BenchConfig`, read from one TOML file, and
the command-line changes to it (``--duration``, ``--scenario``, ``--seed``, ...)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hil.config.limits import (
    MAX_CONFIG_BYTES,
    SEED_MAX,
    TIME_SCALE_RANGE,
    check_duration,
    check_range,
)
from hil.config.parse import parse_config
from hil.config.scenario import load_scenario_file, parse_scenario, with_stimuli
from hil.config.schema import BusSettings, LinkConfig, ScenarioConfig, TimingConfig
from hil.config.section import Section
from hil.errors import ConfigError
from hil.faults.schedule import FaultEntry, FaultSchedule
from hil.inputs import read_toml
from hil.plant.params import (
    DcLinkParams,
    Integrator,
    InverterParams,
    PmsmParams,
    SafetyParams,
    SensorParams,
)

if TYPE_CHECKING:
    from firmware_model.config import FirmwareConfig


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
        return parse_config(data, source, path, cls)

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
        _file, data = load_scenario_file(str(file.resolve()), None, f"--scenario {file}")
        scenario = replace(parse_scenario(Section(str(file), "", data)), source=file)
        # the old scenario's faults go with it; those added on top (--faults, --fault) stay
        added = self.faults.entries[len(self.scenario.faults.entries):]
        firmware, scenario = with_stimuli(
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
