"""A campaign's folder: each finished run's row and files, and the result tables.

``DIR/runs/<cell>/`` holds ``row.json`` (written last, atomically: a run is finished when
it has one), ``metrics.json``, ``trace.npz`` and ``drive.json`` (what ``hil report`` and
:meth:`hil.testing.result.BenchRun.load` read). ``DIR/results.csv`` and
``DIR/results.jsonl`` have one row per run: ``cell``, the axes, ``passed``, ``status``
(``passed``, ``failed``: its criteria; ``error``: the run itself failed; ``infrastructure``:
lost, retried on the next command), ``message``, ``worker``, ``run_wall_s``, ``attempts``,
then every ``metrics.json`` key, nested keys joined with dots (``faults.0.kind``).
``DIR/junit.xml`` has one test case per run.

A run's files are renamed into place whole but not ``fsync``-ed: a finished run must
survive its campaign's process ending (Ctrl-C, kill, a lost scheduler), which the rename
alone gives (the data is in the kernel's page cache once written). Only a crash of the
operating system can lose it, and then the run reads as unfinished (``row.json`` absent
or unparsable) and runs again. Two ``fsync`` calls per run cost the parent, which shares
the cores with the workers, about 8 ms each run; the result tables and the summary,
written once at the end, keep theirs.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any
from xml.etree import ElementTree as ET

from hil.store.files import atomic_file, write_json

if TYPE_CHECKING:
    from collections.abc import Iterable, Sequence

    from hil.campaign.cells import Cell

FIXED_COLUMNS = ("passed", "status", "message", "worker", "run_wall_s", "attempts")
"""The columns between the axes and the metrics."""
DONE_STATUSES = ("passed", "failed", "error")
"""Statuses of a finished run (an ``infrastructure`` row is run again)."""


def flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dicts and lists as one level, keys joined with dots (``a.0.b``)."""
    out: dict[str, Any] = {}
    if isinstance(value, dict):
        for key, item in value.items():
            out.update(flatten(item, f"{prefix}{key}."))
    elif isinstance(value, list) and value and any(isinstance(v, dict | list) for v in value):
        for i, item in enumerate(value):
            out.update(flatten(item, f"{prefix}{i}."))
    elif isinstance(value, list):
        out[prefix[:-1]] = json.dumps(value)
    else:
        out[prefix[:-1]] = value
    return out


def criteria_of(cell: Cell) -> list[str]:
    """The criteria judging a cell, as written in its row."""
    return [c.describe() for c in cell.task.criteria]


def load_finished(out: Path, cells: Sequence[Cell]) -> dict[str, dict[str, Any]]:
    """Rows of runs already finished under the same criteria (skipped on resume)."""
    rows: dict[str, dict[str, Any]] = {}
    for cell in cells:
        path = out / cell.task.artifacts / "row.json"
        try:
            row = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if row.get("status") in DONE_STATUSES and row.get("criteria") == criteria_of(cell):
            rows[cell.id] = row
    return rows


def save_run(out: Path, cell: Cell, row: dict[str, Any]) -> dict[str, Any]:
    """Write a run's files and then its ``row.json``; the stored row (files left out)."""
    folder = out / cell.task.artifacts
    folder.mkdir(parents=True, exist_ok=True)
    files: dict[str, bytes] = row.pop("files", {}) or {}
    for name, data in files.items():  # renamed into place, not fsync-ed (module docstring)
        with atomic_file(folder / name, durable=False) as handle:
            handle.write(data)
    stored = {"cell": cell.id, "axes": cell.labels, **row, "criteria": criteria_of(cell),
              "reproduce": cell.reproduce}
    if row.get("metrics"):
        write_json(folder / "metrics.json", row["metrics"], durable=False)
    write_json(folder / "row.json", stored, durable=False)
    return stored


def table_rows(cells: Sequence[Cell], rows: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """One flat row per cell that has one, in cell order."""
    out: list[dict[str, Any]] = []
    for cell in cells:
        row = rows.get(cell.id)
        if row is None:
            continue
        flat: dict[str, Any] = {"cell": cell.id, **cell.labels}
        for key in FIXED_COLUMNS:
            flat[key] = row.get(key)
        for key, value in flatten(row.get("metrics") or {}).items():
            flat.setdefault(key, value)
        out.append(flat)
    return out


def columns_of(rows: Iterable[dict[str, Any]]) -> list[str]:
    """Every key of the rows, in first-seen order."""
    keys: dict[str, None] = {}
    for row in rows:
        keys.update(dict.fromkeys(row))
    return list(keys)


def _csv_value(value: Any) -> Any:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    return value


def write_tables(out: Path, flat: list[dict[str, Any]], *, name: str) -> None:
    """``results.csv``, ``results.jsonl`` and ``junit.xml`` (atomically each)."""
    columns = columns_of(flat)
    text = io.StringIO(newline="")
    writer = csv.writer(text)
    writer.writerow(columns)
    for row in flat:
        writer.writerow([_csv_value(row.get(c)) for c in columns])
    with atomic_file(out / "results.csv") as handle:
        handle.write(text.getvalue().encode("utf-8"))
    lines = "".join(json.dumps(row, allow_nan=False, default=str) + "\n" for row in flat)
    with atomic_file(out / "results.jsonl") as handle:
        handle.write(lines.encode("utf-8"))
    with atomic_file(out / "junit.xml") as handle:
        handle.write(junit_xml(flat, name=name))


def junit_xml(flat: list[dict[str, Any]], *, name: str) -> bytes:
    """One ``testcase`` per run: a ``failure`` for its criteria, an ``error`` when the run
    failed or was lost; its run folder as the ``hil_artifacts`` property."""
    suite = ET.Element("testsuite", name=name, tests=str(len(flat)))
    counts = {"failures": 0, "errors": 0}
    total = 0.0
    for row in flat:
        axes = ", ".join(f"{k}={row[k]}" for k in row if k not in ("cell", *FIXED_COLUMNS)
                         and k in _axis_keys(row))
        wall = float(row.get("run_wall_s") or 0.0)
        total += wall
        case = ET.SubElement(suite, "testcase", classname=f"campaign.{name}",
                             name=f"{row['cell']} [{axes}]", time=f"{wall:.3f}")
        props = ET.SubElement(case, "properties")
        ET.SubElement(props, "property", name="hil_artifacts", value=f"runs/{row['cell']}")
        ET.SubElement(props, "property", name="worker", value=str(row.get("worker") or ""))
        message = str(row.get("message") or "")
        if row.get("status") == "failed":
            counts["failures"] += 1
            node = ET.SubElement(case, "failure", message=message.splitlines()[0] if message
                                 else "failed")
            node.text = message
        elif row.get("status") in ("error", "infrastructure"):
            counts["errors"] += 1
            node = ET.SubElement(case, "error", message=message.splitlines()[0] if message
                                 else str(row.get("status")))
            node.text = message
    suite.set("failures", str(counts["failures"]))
    suite.set("errors", str(counts["errors"]))
    suite.set("time", f"{total:.3f}")
    ET.indent(suite)
    data: bytes = ET.tostring(suite, encoding="utf-8", xml_declaration=True)
    return data


def _axis_keys(row: dict[str, Any]) -> list[str]:
    """The axis columns of a flat row: those between ``cell`` and ``passed``."""
    keys = list(row)
    return keys[1:keys.index("passed")] if "passed" in keys else []


__all__ = ["Path", "flatten", "load_finished", "save_run", "table_rows", "write_tables"]
