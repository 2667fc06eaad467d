"""The scenario: a file a config names or an inline ``[scenario]`` -> :class:`ScenarioConfig`
(load profile, moves, drive commands, faults, stimuli)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from firmware_model.config import FirmwareConfig, Move, PositionMove
from firmware_model.drive import DriveCommand
from hil.config.limits import SEED_MAX, TORQUE_LIMIT
from hil.config.schema import ScenarioCommand, ScenarioConfig
from hil.config.section import Section
from hil.errors import ConfigError
from hil.faults.schedule import FaultSchedule, parse_entries
from hil.inputs import MAX_TOML_BYTES, read_toml
from hil.plant.params import LoadProfile, table_profile
from hil.stimuli.apply import apply_stimuli
from hil.stimuli.stimulus import Stimulus
from hil.stimuli.stimulus import from_table as stimulus_from_table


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


def with_stimuli(firmware: FirmwareConfig, scenario: ScenarioConfig,
                 source: str) -> tuple[FirmwareConfig, ScenarioConfig]:
    """The firmware and scenario with the scenario's stimuli applied (its load profile
    takes a ``t_load`` stimulus; :mod:`hil.stimuli.apply`)."""
    try:
        firmware, load = apply_stimuli(firmware, scenario.load, scenario.stimuli)
    except ValueError as exc:
        raise ConfigError(f"{source}: stimuli: {exc}") from exc
    return firmware, replace(scenario, load=load)


def scenario_entry(raw: object, path: Path | None, source: str) -> ScenarioConfig:
    """``scenario = "file.toml"`` (relative to the config) or an inline ``[scenario]``."""
    if not isinstance(raw, str):
        return parse_scenario(Section(source, "scenario", raw))
    file, data = load_scenario_file(raw, path, source)
    return replace(parse_scenario(Section(str(file), "", data)), source=file)


def _load_rows(s: Section, key: str, columns: tuple[str, ...]) -> list[tuple[float, ...]]:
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


def _load(s: Section) -> LoadProfile:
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
        return (table_profile(t0, tuple(table)) if has_table
                else LoadProfile(t_load_initial=t0, steps=tuple(steps), ramps=tuple(ramps)))
    except ValueError as exc:
        raise s.error(key, str(exc)) from exc


def _moves(s: Section) -> tuple[Move | PositionMove, ...]:
    moves_raw = s.raw("moves", [])
    if not isinstance(moves_raw, list):
        raise s.error("moves", f"expected an array of tables [[{s.qualified('moves')}]]")
    moves: list[Move | PositionMove] = []
    for i, item in enumerate(moves_raw):
        m = Section(s.source, s.qualified(f"moves[{i}]"), item)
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
    return tuple(moves)


def _commands(s: Section) -> tuple[ScenarioCommand, ...]:
    commands_raw = s.raw("commands", [])
    if not isinstance(commands_raw, list):
        raise s.error("commands", f"expected an array of tables [[{s.qualified('commands')}]]")
    commands: list[ScenarioCommand] = []
    names = {c.name.lower(): c for c in DriveCommand if c is not DriveCommand.NOP}
    for i, item in enumerate(commands_raw):
        c = Section(s.source, s.qualified(f"commands[{i}]"), item)
        commands.append(ScenarioCommand(
            at=c.number("at", lo=0.0, hi=1e6),
            command=names[c.string("command", choices=tuple(names))]))
        c.done()
    return tuple(commands)


def _stimuli(s: Section) -> tuple[Stimulus, ...]:
    stimuli_raw = s.raw("stimuli", [])
    if not isinstance(stimuli_raw, list):
        raise s.error("stimuli", f"expected an array of tables [[{s.qualified('stimuli')}]]")
    stimuli: list[Stimulus] = []
    for i, item in enumerate(stimuli_raw):
        if not isinstance(item, dict):
            raise s.error(f"stimuli[{i}]", "expected a table")
        try:
            stimuli.append(stimulus_from_table(item))
        except ValueError as exc:
            raise s.error(f"stimuli[{i}]", str(exc)) from exc
    return tuple(stimuli)


def parse_scenario(s: Section) -> ScenarioConfig:
    """A scenario table (``[scenario]``, or a scenario file's top level)."""
    duration = s.number("duration", positive=True)
    seed = s.integer("seed", 1, lo=0, hi=SEED_MAX)
    load = _load(s)
    moves = _moves(s)
    commands = _commands(s)
    if [c.at for c in commands] != sorted(c.at for c in commands):
        raise s.error("commands", "commands must be in increasing time order")
    starts = [m.start for m in moves]
    if starts != sorted(starts):
        raise s.error("moves", "moves must be in increasing start order")
    faults = FaultSchedule(parse_entries(s.raw("faults", []),
                                         f"{s.source}: {s.qualified('faults')}"))
    stimuli = _stimuli(s)
    s.done()
    return ScenarioConfig(duration=duration, seed=seed, load=load, moves=moves,
                          commands=commands, faults=faults, stimuli=stimuli)
