"""The campaign file (``hil campaign CAMPAIGN.toml``): its axes, modes and pass criteria.

::

    [campaign]
    name = "smoke"               # default: the file's stem
    duration_s = 0.03            # every run's scenario duration (default: the scenario's)
    retries = 1                  # resubmissions of runs lost to the infrastructure
    keep_traces = true           # write DIR/runs/<cell>/trace.npz (hil report reads it)

    [axes]                       # the Cartesian product of these is the campaign
    configs = ["../paper_foc.toml", "../paper_mpc_speed_p.toml"]   # relative to this file
    scenarios = ["../scenarios/position_move.toml"]   # default: each config's own
    faults = ["none", "../faults/drop_1_in_25.toml", "open_phase@0.02:phase=a",
              { name = "mix", faults = ["drop@0:every=25", "current_offset@0.01:offset=0.5"] }]
    seeds = [1, 2, 3]            # default: each scenario's own seed
    modes = ["offline"]          # "offline" (default) and/or "lockstep"
    [axes.grid]                  # dotted config keys, as hil sweep --grid
    "controller.i_max" = [30.0, 40.0]

    [set]                        # fixed overrides of every run, as hil sweep --set
    "sensors.current_noise_std" = 0.02

    [[criteria]]                 # hil.testing.checks, see hil.campaign.criteria
    check = "metric_below"
    key = "position_error_rms_rad"
    limit = 0.05

Every error names the file and the key (exit 2).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from hil.campaign.criteria import Criterion, parse_criterion
from hil.config import SEED_MAX
from hil.errors import ConfigError
from hil.faults.files import load_fault_file
from hil.faults.schedule import FaultEntry, parse_cli_fault
from hil.inputs import read_toml

MODES = ("offline", "lockstep")
"""Modes a campaign run may take (real time needs a quiet machine, not a campaign)."""

NO_FAULTS = "none"
"""The label of the empty fault schedule."""

MAX_CELLS = 100_000
"""More cells than this is refused before anything runs (a typo in an axis, not a plan)."""


@dataclass(frozen=True, slots=True)
class ConfigAxis:
    """A config of the ``configs`` axis: its label (file stem) and path."""

    label: str
    path: Path


@dataclass(frozen=True, slots=True)
class ScenarioAxis:
    """A scenario file of the ``scenarios`` axis (None: the config's own)."""

    label: str
    path: Path | None


@dataclass(frozen=True, slots=True)
class FaultsAxis:
    """A fault schedule of the ``faults`` axis, appended to the scenario's own faults."""

    label: str
    entries: tuple[FaultEntry, ...]
    args: tuple[str, ...]
    """The same schedule as ``hil simulate`` options (``--faults FILE`` / ``--fault S``)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class Campaign:
    """A parsed campaign file."""

    path: Path
    name: str
    configs: tuple[ConfigAxis, ...]
    scenarios: tuple[ScenarioAxis, ...]
    faults: tuple[FaultsAxis, ...]
    seeds: tuple[int | None, ...]
    modes: tuple[str, ...]
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    fixed: tuple[tuple[str, Any], ...]
    criteria: tuple[Criterion, ...]
    duration_s: float | None = None
    retries: int = 1
    keep_traces: bool = True

    def axis_labels(self) -> dict[str, tuple[str, ...]]:
        """Every axis and its labels (what ``when`` selectors and the tables name)."""
        out: dict[str, tuple[str, ...]] = {
            "config": tuple(c.label for c in self.configs),
            "scenario": tuple(s.label for s in self.scenarios),
            "faults": tuple(f.label for f in self.faults),
            "seed": tuple(seed_label(s) for s in self.seeds),
            "mode": self.modes,
        }
        for key, values in self.grid:
            out[key] = tuple(value_label(v) for v in values)
        return out


def seed_label(seed: int | None) -> str:
    """A seed as the tables show it (``scenario`` when the scenario's own)."""
    return "scenario" if seed is None else str(seed)


def value_label(value: Any) -> str:
    """A grid value as the tables show it."""
    return repr(value) if isinstance(value, str) else str(value)


_TOP = {"campaign", "axes", "set", "criteria"}
_CAMPAIGN = {"name", "duration_s", "retries", "keep_traces"}
_AXES = {"configs", "scenarios", "faults", "seeds", "modes", "grid"}


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign file (ConfigError naming the file and key)."""
    file = Path(path)
    return parse_campaign(read_toml(file, "campaign file"), file)


def _unknown(data: dict[str, Any], known: set[str], where: str) -> None:
    extra = sorted(set(data) - known)
    if extra:
        raise ConfigError(f"{where}: unknown key {extra[0]!r}; known: {', '.join(sorted(known))}")


def _list(data: dict[str, Any], key: str, where: str, default: list[Any] | None) -> list[Any]:
    value = data.get(key, default)
    if value is None:
        raise ConfigError(f"{where}: {key} is required (a list)")
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{where}: {key} must be a non-empty list, got {value!r}")
    return value


def parse_campaign(data: dict[str, Any], file: Path) -> Campaign:
    """Build a :class:`Campaign` from a parsed campaign file at ``file``."""
    src = str(file)
    _unknown(data, _TOP, src)
    head = data.get("campaign", {})
    axes = data.get("axes")
    if not isinstance(head, dict):
        raise ConfigError(f"{src}: [campaign] must be a table")
    if not isinstance(axes, dict):
        raise ConfigError(f"{src}: [axes] is required: configs = [...] at least")
    _unknown(head, _CAMPAIGN, f"{src}: [campaign]")
    _unknown(axes, _AXES, f"{src}: [axes]")
    base = file.parent
    where = f"{src}: [axes]"
    configs = tuple(_config(v, base, where) for v in _list(axes, "configs", where, None))
    scenarios = tuple(_scenario(v, base, where)
                      for v in _list(axes, "scenarios", where, [None]))
    faults = tuple(_faults(v, base, where) for v in _list(axes, "faults", where, [NO_FAULTS]))
    seeds: tuple[int | None, ...] = (tuple(_seed(v, where) for v in _list(axes, "seeds", where,
                                                                        None))
                                     if "seeds" in axes else (None,))
    modes = tuple(_list(axes, "modes", where, ["offline"]))
    for mode in modes:
        if mode not in MODES:
            raise ConfigError(f"{where}: modes: {mode!r} is not one of {', '.join(MODES)}")
    grid = _grid(axes.get("grid", {}), f"{where}.grid")
    fixed = data.get("set", {})
    if not isinstance(fixed, dict) or any(isinstance(v, dict) for v in fixed.values()):
        raise ConfigError(f"{src}: [set] must map dotted keys (quoted) to values")
    for name, labels in (("configs", [c.label for c in configs]),
                         ("scenarios", [s.label for s in scenarios]),
                         ("faults", [f.label for f in faults]),
                         ("seeds", [seed_label(s) for s in seeds]), ("modes", list(modes))):
        dup = sorted({x for x in labels if labels.count(x) > 1})
        if dup:
            raise ConfigError(f"{where}: {name}: {dup[0]!r} appears twice (labels must differ; "
                              "name a fault schedule with { name = ..., faults = [...] })")
    retries = head.get("retries", 1)
    if isinstance(retries, bool) or not isinstance(retries, int) or not 0 <= retries <= 10:
        raise ConfigError(f"{src}: [campaign] retries must be an integer 0..10, got {retries!r}")
    duration = head.get("duration_s")
    if duration is not None and (isinstance(duration, bool) or not isinstance(
            duration, int | float) or not duration > 0):
        raise ConfigError(f"{src}: [campaign] duration_s must be > 0 s, got {duration!r}")
    keep = head.get("keep_traces", True)
    if not isinstance(keep, bool):
        raise ConfigError(f"{src}: [campaign] keep_traces must be true or false")
    name = head.get("name", file.stem)
    if not isinstance(name, str) or not name.strip():
        raise ConfigError(f"{src}: [campaign] name must be a non-empty string")
    campaign = Campaign(
        path=file, name=name, configs=configs, scenarios=scenarios, faults=faults,
        seeds=seeds, modes=modes, grid=grid, fixed=tuple(fixed.items()), criteria=(),
        duration_s=None if duration is None else float(duration), retries=retries,
        keep_traces=keep)
    raw_criteria = data.get("criteria", [])
    if not isinstance(raw_criteria, list):
        raise ConfigError(f"{src}: criteria must be an array of tables ([[criteria]])")
    axis_labels = campaign.axis_labels()
    criteria = tuple(parse_criterion(c, f"{src}: criteria[{i}]", axis_labels)
                     for i, c in enumerate(raw_criteria))
    cells = 1
    for values in axis_labels.values():
        cells *= len(values)
    if cells > MAX_CELLS:
        raise ConfigError(f"{src}: {cells} cells > {MAX_CELLS}: check the axes")
    return replace(campaign, criteria=criteria)


def _path(value: object, base: Path, where: str) -> Path:
    if not isinstance(value, str) or not value.strip():
        raise ConfigError(f"{where}: expected a file name, got {value!r}")
    p = Path(value)
    p = p if p.is_absolute() else Path(os.path.normpath(base / p))
    if not p.is_file():
        raise ConfigError(f"{where}: {value}: no such file ({p})")
    return p


def _config(value: object, base: Path, where: str) -> ConfigAxis:
    p = _path(value, base, f"{where} configs")
    return ConfigAxis(label=p.stem, path=p)


def _scenario(value: object, base: Path, where: str) -> ScenarioAxis:
    if value is None:
        return ScenarioAxis(label="config", path=None)
    p = _path(value, base, f"{where} scenarios")
    return ScenarioAxis(label=p.stem, path=p)


def _seed(value: object, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= SEED_MAX:
        raise ConfigError(f"{where}: seeds: each must be an integer 0..{SEED_MAX}, "
                          f"got {value!r}")
    return value


def _one_fault(text: object, base: Path, where: str) -> tuple[tuple[FaultEntry, ...], str, list[
        str]]:
    """A fault file (``.toml``) or a ``--fault`` string: entries, label, command options."""
    if not isinstance(text, str) or not text.strip():
        raise ConfigError(f"{where}: expected a fault file or KIND@T[+D][:k=v,...], "
                          f"got {text!r}")
    if text.endswith(".toml"):
        p = _path(text, base, where)
        return load_fault_file(p), p.stem, ["--faults", str(p)]
    return (parse_cli_fault(text),), text, ["--fault", text]


def _faults(value: object, base: Path, where: str) -> FaultsAxis:
    where = f"{where} faults"
    if value == NO_FAULTS:
        return FaultsAxis(label=NO_FAULTS, entries=(), args=())
    if isinstance(value, dict):
        extra = sorted(set(value) - {"name", "faults"})
        name, items = value.get("name"), value.get("faults")
        if extra or not isinstance(name, str) or not isinstance(items, list) or not items:
            raise ConfigError(f"{where}: a named schedule is {{ name = \"...\", faults = "
                              f"[\"KIND@T...\", \"file.toml\"] }}, got {value!r}")
        entries: list[FaultEntry] = []
        args: list[str] = []
        for item in items:
            more, _label, opts = _one_fault(item, base, f"{where} {name}")
            entries += more
            args += opts
        return FaultsAxis(label=name, entries=tuple(entries), args=tuple(args))
    entries_t, label, opts = _one_fault(value, base, where)
    return FaultsAxis(label=label, entries=entries_t, args=tuple(opts))


def _grid(raw: object, where: str) -> tuple[tuple[str, tuple[Any, ...]], ...]:
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: must be a table of \"dotted.key\" = [values]")
    out: list[tuple[str, tuple[Any, ...]]] = []
    for key, values in _flatten_keys(raw, ""):
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{where}: {key} must be a non-empty list of values")
        out.append((key, tuple(values)))
    return tuple(out)


def _flatten_keys(raw: dict[str, Any], prefix: str) -> list[tuple[str, Any]]:
    """``{"a": {"b": [..]}}`` and ``{"a.b": [..]}`` alike as ``("a.b", [..])``."""
    out: list[tuple[str, Any]] = []
    for key, value in raw.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out += _flatten_keys(value, f"{name}.")
        else:
            out.append((name, value))
    return out
