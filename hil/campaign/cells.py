"""The cells of a campaign: one self-contained run each, with a content-addressed id.

A cell's id is the first 12 hex digits of the SHA-256 of its effective config (plant,
firmware, scenario, fault schedule, duration and seed, as :func:`hil.report.outputs.jsonable`
writes them, file locations left out), its mode and the code version
(:func:`hil.runtime.manifest.code_version`): the same run has the same id in every
campaign and on every executor, and a changed input is a new cell.
"""

from __future__ import annotations

import copy
import hashlib
import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hil.campaign.grid import grid_points, point_document
from hil.campaign.spec import NO_FAULTS, seed_label, value_label
from hil.config import BenchConfig, inline_scenario, load_scenario_file
from hil.errors import ConfigError
from hil.faults.physical import check_supported
from hil.faults.schedule import Mode
from hil.inputs import read_toml
from hil.store.files import jsonable

if TYPE_CHECKING:
    from hil.campaign.criteria import Criterion
    from hil.campaign.spec import Campaign, ConfigAxis, FaultsAxis, ScenarioAxis
    from hil.faults.schedule import FaultEntry

ID_DIGITS = 12
"""Hex digits of a cell id (48 bits: no collision among millions of cells)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class CellTask:
    """What a worker needs to run one cell (picklable, no file access needed)."""

    cell: str
    labels: tuple[tuple[str, str], ...]
    """(axis, label) in axis order: config, scenario, faults, seed, mode, grid keys."""
    document: dict[str, Any]
    """The config's TOML document, scenario inlined, overrides applied."""
    config_path: str
    faults: tuple[FaultEntry, ...]
    fault_args: tuple[str, ...]
    """The same schedule as ``hil bench`` options (lockstep runs read the fault files)."""
    seed: int | None
    duration_s: float | None
    mode: str
    criteria: tuple[Criterion, ...]
    keep_trace: bool
    artifacts: str
    """The run's folder relative to the campaign's ``--out`` (``runs/<cell>``)."""

    def build(self) -> BenchConfig:
        """The effective config (ConfigError when invalid)."""
        label = ", ".join(f"{k}={v}" for k, v in self.labels)
        config = BenchConfig.from_dict(copy.deepcopy(self.document),
                                       source=f"{self.config_path} [{label}]",
                                       path=Path(self.config_path))
        if self.duration_s is not None:
            config = config.with_duration(self.duration_s)
        if self.seed is not None:
            config = config.with_seed(self.seed)
        if self.faults:
            config = config.with_faults(self.faults)
        return config


@dataclass(frozen=True, slots=True, kw_only=True)
class Cell:
    """A cell as the campaign's tables name it."""

    task: CellTask
    reproduce: str
    """The ``hil simulate`` / ``hil bench`` command of the same run ('' when grid or
    ``[set]`` keys make it a campaign-only run)."""

    @property
    def id(self) -> str:
        """The content-addressed id."""
        return self.task.cell

    @property
    def labels(self) -> dict[str, str]:
        """Axis -> label."""
        return dict(self.task.labels)


def _strip_locations(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _strip_locations(v) for k, v in value.items() if k not in ("path", "source")}
    if isinstance(value, list):
        return [_strip_locations(v) for v in value]
    return value


def cell_id(config: BenchConfig, mode: str, code: dict[str, Any]) -> str:
    """The content address of a run (see the module docstring)."""
    content = {"config": _strip_locations(jsonable(config)), "mode": mode, "code": code}
    text = json.dumps(content, sort_keys=True, default=repr, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:ID_DIGITS]


def _base_document(axis: ConfigAxis) -> dict[str, Any]:
    return inline_scenario(read_toml(axis.path, "config"), axis.path, str(axis.path))


def _with_scenario(doc: dict[str, Any], scenario: ScenarioAxis) -> dict[str, Any]:
    if scenario.path is None:
        return doc
    _file, table = load_scenario_file(str(scenario.path), None, f"scenarios {scenario.path}")
    return {**doc, "scenario": table}


def _reproduce(campaign: Campaign, cfg: ConfigAxis, scen: ScenarioAxis, faults: FaultsAxis,  # noqa: PLR0917
               seed: int | None, mode: str, cell: str) -> str:
    if campaign.grid or campaign.fixed:
        return ""
    cmd = (["hil", "simulate", str(cfg.path)] if mode == "offline"
           else ["hil", "bench", str(cfg.path), "--mode", mode])
    cmd += ["--out", f"runs/{cell}"]
    if scen.path is not None:
        cmd += ["--scenario", str(scen.path)]
    if campaign.duration_s is not None:
        cmd += ["--duration", repr(campaign.duration_s)]
    if seed is not None:
        cmd += ["--seed", str(seed)]
    cmd += [a if a.startswith("--") else _quote(a) for a in faults.args]
    return " ".join(cmd)


def _quote(text: str) -> str:
    return text if all(c.isalnum() or c in "@+:=,._/-" for c in text) else f"'{text}'"


def expand(campaign: Campaign, code: dict[str, Any]) -> list[Cell]:
    """Every cell of the campaign (last axis fastest), each validated as a config file
    would be: an unknown key or a bad value is a ConfigError (exit 2) before any run."""
    cells: list[Cell] = []
    points = grid_points([(k, list(v)) for k, v in campaign.grid]) or [{}]
    fixed = dict(campaign.fixed)
    seen: dict[str, dict[str, str]] = {}
    for cfg in campaign.configs:
        base = _base_document(cfg)
        for scen in campaign.scenarios:
            doc_s = _with_scenario(base, scen)
            for point in points:
                doc = point_document(doc_s, fixed, point, str(campaign.path))
                for faults in campaign.faults:
                    for seed in campaign.seeds:
                        for mode in campaign.modes:
                            labels = (("config", cfg.label), ("scenario", scen.label),
                                      ("faults", faults.label), ("seed", seed_label(seed)),
                                      ("mode", mode),
                                      *((k, value_label(v)) for k, v in point.items()))
                            task = CellTask(
                                cell="", labels=labels, document=doc,
                                config_path=str(cfg.path), faults=faults.entries,
                                fault_args=faults.args, seed=seed,
                                duration_s=campaign.duration_s, mode=mode,
                                criteria=tuple(c for c in campaign.criteria
                                               if c.applies(dict(labels))),
                                keep_trace=campaign.keep_traces, artifacts="")
                            config = task.build()
                            check_supported(config.faults)
                            config.faults.check_mode(Mode(mode))
                            cid = cell_id(config, mode, code)
                            if cid in seen:
                                raise ConfigError(
                                    f"{campaign.path}: cells {seen[cid]} and {dict(labels)} "
                                    "are the same run (an axis value changes nothing)")
                            seen[cid] = dict(labels)
                            task = _replace_id(task, cid)
                            cells.append(Cell(task=task, reproduce=_reproduce(
                                campaign, cfg, scen, faults, seed, mode, cid)))
    return cells


def _replace_id(task: CellTask, cid: str) -> CellTask:
    return replace(task, cell=cid, artifacts=f"runs/{cid}")


__all__ = ["NO_FAULTS", "Cell", "CellTask", "cell_id", "expand"]
