"""A parsed bench config document -> a :class:`~hil.config.bench.BenchConfig` (each
section read and checked, the controller designed, the stimuli applied)."""

from __future__ import annotations

import math
import os
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from hil.config.controller import parse_controller
from hil.config.design import design_firmware
from hil.config.limits import TIME_SCALE_RANGE, check_duration
from hil.config.motor import parse_firmware_motor, parse_motor
from hil.config.scenario import scenario_entry, with_stimuli
from hil.config.schema import (
    DEFAULT_MAX_INVALID_MEASUREMENTS,
    PER_RUN,
    BenchMode,
    BusSettings,
    LinkConfig,
    TimingConfig,
)
from hil.config.section import Section
from hil.errors import ConfigError
from hil.link.e2e import E2E_KEY_MAX, check_e2e_key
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
    MissedCommand,
    SafeState,
    SafetyParams,
    SensorParams,
)

if TYPE_CHECKING:
    from pathlib import Path

    from hil.config.bench import BenchConfig
    from hil.plant.params import PmsmParams


def parse_config(data: dict[str, Any], source: str, path: Path | None,
                 into: type[BenchConfig]) -> BenchConfig:
    """The config ``into`` (:class:`~hil.config.bench.BenchConfig`, which calls this) of
    every section of ``data`` (``source`` names it in errors; ``path`` is the file a
    scenario file is relative to).

    Raises
    ------
    ConfigError
        A key is unknown, mistyped or non-physical, or a designed quantity out of range.
    """
    root = Section(source, "config", data)
    root.name = ""
    name = root.string("name", path.stem if path is not None else "bench")
    motor = parse_motor(Section(source, "motor", root.raw("motor")))
    inverter_s = Section(source, "inverter", root.raw("inverter", {}))
    inverter = InverterParams(
        u_dc=inverter_s.number("u_dc", 48.0, positive=True, lo=0.1, hi=1e4))
    inverter_s.done()
    sensors = _sensors(Section(source, "sensors", root.raw("sensors", {})))
    scenario = scenario_entry(root.raw("scenario"), path, source)
    timing = _timing(Section(source, "timing", root.raw("timing", {})))
    bus = _bus(Section(source, "bus", root.raw("bus", {})))
    old = root.raw("faults", None)
    if old is not None:
        keys = ", ".join(sorted(old)) if isinstance(old, dict) else "faults"
        raise ConfigError(
            f"{source}: [faults] ({keys}) is replaced by the fault schedule: write "
            '[[scenario.faults]] kind = "drop", start_s = 0.0, every = 25, '
            'target = "measurement" (or "command"), or pass --fault '
            "drop@0:every=25,target=measurement / --faults FILE")
    link = _link(Section(source, "link", root.raw("link", {})))
    safety = _safety(Section(source, "safety", root.raw("safety", {})),
                     motor, inverter, sensors)
    dc_raw = root.raw("dc_link", None)
    dc_link = (None if dc_raw is None
               else _dc_link(Section(source, "dc_link", dc_raw), inverter))
    plant_s = Section(source, "plant", root.raw("plant", {}))
    integrator = Integrator(plant_s.string(
        "integrator", Integrator.CLOSED_FORM.value,
        choices=tuple(kind.value for kind in Integrator)))
    plant_s.done()
    believed, encoder_offset = parse_firmware_motor(
        Section(source, "firmware", root.raw("firmware", {})), motor)
    spec = parse_controller(Section(source, "controller", root.raw("controller")),
                            believed, sensors.encoder_counts)
    firmware = design_firmware(spec, believed, inverter, sensors, scenario, timing,
                               encoder_offset, source)
    # the drive's own power stage: what it applies when no fresh command came
    firmware = replace(firmware, missed_holds=safety.missed_command is MissedCommand.HOLD)
    firmware, scenario = with_stimuli(firmware, scenario, source)
    if root.data:
        unknown = ", ".join(sorted(root.data))
        raise ConfigError(f"{source}: unknown top-level key(s)/section(s): {unknown}")
    check_duration(f"{source}: scenario.duration", scenario.duration,
                   firmware.control_period)
    return into(path=path, name=name, motor=motor, inverter=inverter, sensors=sensors,
                scenario=scenario, firmware=firmware, timing=timing, bus=bus,
                faults=scenario.faults, safety=safety, link=link, dc_link=dc_link,
                integrator=integrator)


def _link(s: Section) -> LinkConfig:
    link = LinkConfig(
        e2e_max_delta_counter=s.integer("e2e_max_delta_counter", DEFAULT_MAX_DELTA,
                                        lo=1, hi=MAX_DELTA_LIMIT),
        e2e_min_ok_to_valid=s.integer("e2e_min_ok_to_valid", DEFAULT_MIN_OK, lo=1, hi=255),
        max_invalid_measurements=s.integer(
            "max_invalid_measurements", DEFAULT_MAX_INVALID_MEASUREMENTS, lo=1,
            hi=1_000_000),
        resync_silence_periods=s.integer(
            "resync_silence_periods", DEFAULT_RESYNC_SILENCE, lo=1, hi=100_000),
    )
    s.done()
    return link


def _sensors(s: Section) -> SensorParams:
    sensors = SensorParams(
        current_noise_std=s.number("current_noise_std", 0.05, lo=0.0, hi=1e3),
        adc_lsb=s.number("adc_lsb", 1.0 / 32.0, positive=True, lo=1e-6, hi=100.0),
        adc_bits=s.integer("adc_bits", 12, lo=2, hi=16),
        encoder_counts=s.integer("encoder_counts", 65536, lo=4, hi=65536),
    )
    s.done()
    return sensors


def _dc_link(s: Section, inverter: InverterParams) -> DcLinkParams:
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


def _safety(s: Section, motor: PmsmParams, inverter: InverterParams,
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


def _timing(s: Section) -> TimingConfig:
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
        plant_cpus=_cpus(s, "plant_cpus"),
        firmware_cpus=_cpus(s, "firmware_cpus"),
        cpu_placement=s.string("cpu_placement", "none", choices=("none", "auto")),
    )
    s.done()
    return timing

def _cpus(s: Section, key: str) -> tuple[int, ...]:
    raw = s.raw(key, [])
    if not isinstance(raw, list) or not all(
            isinstance(c, int) and not isinstance(c, bool) and c >= 0 for c in raw):
        raise s.error(key, f"must be a list of CPU ids >= 0, got {raw!r}")
    available = os.cpu_count() or 1
    if any(c >= available for c in raw):
        raise s.error(key, f"CPU ids must be < {available} (this machine's CPUs), "
                      f"got {raw!r}")
    return tuple(raw)

def _e2e_key(s: Section) -> int | None:
    value = s.raw("e2e_key", PER_RUN)
    if value == PER_RUN:
        return None
    try:
        return check_e2e_key(value)
    except ValueError:
        raise s.error("e2e_key", f'expected "{PER_RUN}" or an integer 0..{E2E_KEY_MAX}, '
                      f"got {value!r}") from None


def _bus(s: Section) -> BusSettings:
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
        e2e_key=_e2e_key(s),
        use_python_can_config=s.boolean("use_python_can_config", False),
        timing=tuple(sorted(timing.items())),
        kwargs=tuple(sorted(extra.items())),
        given=given,
    )
    s.done()
    return bus

