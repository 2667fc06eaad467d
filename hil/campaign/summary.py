"""``summary.md`` of a campaign: counts, the pass matrix, the worst cases, and the command
that reproduces any single run."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from collections.abc import Sequence

    from hil.campaign.cells import Cell

WORST = 10
"""Failing cells listed under "Worst cases"."""


def headline(text: str) -> str:
    """A check's message in one line: which check failed and what was measured."""
    lines = [ln.strip() for ln in (text or "").strip().splitlines()]
    if not lines:
        return ""
    head = lines[0].split(" (")[0] if " failed (" in lines[0] else lines[0]
    measured = next((ln for ln in lines if ln.startswith("measured:")), "")
    return f"{head}: {measured}" if measured else head


def _md(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _matrix(cells: Sequence[Cell], rows: dict[str, dict[str, Any]]) -> list[str]:
    """Rows: config x scenario; columns: fault schedules; entries: passed/total."""
    columns: dict[str, None] = {}
    lines_of: dict[tuple[str, str], dict[str, list[int]]] = {}
    for cell in cells:
        labels = cell.labels
        columns[labels["faults"]] = None
        entry = lines_of.setdefault((labels["config"], labels["scenario"]), {})
        counts = entry.setdefault(labels["faults"], [0, 0, 0])
        row = rows.get(cell.id)
        if row is None:
            counts[2] += 1
            continue
        counts[1] += 1
        counts[0] += bool(row.get("passed"))
    head = ["config", "scenario", *columns]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (config, scenario), entry in lines_of.items():
        items = []
        for col in columns:
            ok, ran, missing = entry.get(col, [0, 0, 0])
            mark = "✅" if ok == ran and not missing else ("❌" if ok < ran else "…")
            items.append(f"{mark} {ok}/{ran + missing}")
        out.append(f"| {config} | {scenario} | " + " | ".join(items) + " |")
    return out


def write_summary(cells: Sequence[Cell], rows: dict[str, dict[str, Any]], *, name: str,
                  command: str, campaign_file: str, out_dir: str, executor: str) -> str:
    """The summary's Markdown text."""
    ran = [rows[c.id] for c in cells if c.id in rows]
    passed = sum(bool(r.get("passed")) for r in ran)
    by_status: dict[str, int] = {}
    for r in ran:
        by_status[str(r.get("status"))] = by_status.get(str(r.get("status")), 0) + 1
    missing = len(cells) - len(ran)
    lines = [f"# Campaign {name}", "",
             f"`{command}` on {executor}", "",
             f"{len(cells)} runs: {passed} passed, {by_status.get('failed', 0)} failed their "
             f"criteria, {by_status.get('error', 0)} errors, "
             f"{by_status.get('infrastructure', 0)} lost to the infrastructure, "
             f"{missing} not run.", "",
             "## Pass matrix", "",
             "Passed runs of all seeds, modes and grid points; ✅ all passed, ❌ some failed, "
             "… some not run.", "", *_matrix(cells, rows), ""]
    bad = [(c, rows[c.id]) for c in cells if c.id in rows and not rows[c.id].get("passed")]
    lines += ["## Worst cases", ""]
    if not bad:
        lines += ["Every run that ran passed.", ""]
    else:
        lines += ["| cell | axes | status | message |", "|---|---|---|---|"]
        for cell, row in bad[:WORST]:
            axes = ", ".join(f"{k}={v}" for k, v in cell.labels.items())
            lines.append(f"| [{cell.id}]({cell.task.artifacts}/) | {_md(axes)} | "
                         f"{row.get('status')} | {_md(headline(str(row.get('message'))))} |")
        if len(bad) > WORST:
            lines.append(f"\n{len(bad) - WORST} more in results.csv (passed = False).")
        lines.append("")
    lines += ["## Reproducing a run", "",
              "Any single run again, with the same result:", "", "```",
              f"hil campaign {campaign_file} --out {out_dir} --only CELL", "```", ""]
    lines += ["## Runs", "", "| cell | axes | passed | worker | reproduce |",
              "|---|---|---|---|---|"]
    for cell in cells:
        got = rows.get(cell.id)
        axes = ", ".join(f"{k}={v}" for k, v in cell.labels.items())
        status = "not run" if got is None else ("✅" if got.get("passed") else
                                                f"❌ {got.get('status')}")
        worker = "" if got is None else str(got.get("worker") or "")
        how = f"`{cell.reproduce}`" if cell.reproduce else f"`--only {cell.id}`"
        lines.append(f"| [{cell.id}]({cell.task.artifacts}/) | {_md(axes)} | {status} | "
                     f"{_md(worker)} | {_md(how)} |")
    return "\n".join(lines) + "\n"
