"""``hil campaign``'s engine room: expand, resume, run on the seam, write the results.

Every cell is validated before anything runs (exit 2). Runs already finished in ``--out``
under the same criteria are kept, not rerun; runs lost to the infrastructure are run again;
``--only CELL`` reruns exactly the cells named. Each finished run is written the moment it
arrives, so an interrupt (Ctrl-C, a lost scheduler) keeps every run that finished, and the
tables and summary are rewritten, whatever ended the command, from every finished run.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from hil.campaign.cells import expand
from hil.campaign.engine import Outcome, ProgressFn, Task, run_tasks
from hil.campaign.executors import PoolSeam
from hil.campaign.spec import load_campaign
from hil.campaign.store import load_finished, save_run, table_rows, write_tables
from hil.campaign.summary import write_summary
from hil.campaign.worker import run_cell, warm_up, worker_name
from hil.ending import ignore_signals
from hil.errors import ConfigError
from hil.runtime.manifest import code_version
from hil.store.files import OutDirLock, atomic_file, prepare_out_dir

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence
    from pathlib import Path

    from hil.campaign.cells import Cell
    from hil.campaign.executors import Seam


@dataclass(slots=True)
class CampaignResult:
    """What a campaign command did."""

    cells: list[Cell]
    selected: list[Cell]
    rows: dict[str, dict[str, Any]]
    ran: int = 0
    skipped: int = 0
    executor: str = ""
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def exit_code(self) -> int:
        """3 runs lost, 1 a run failed (its criteria or itself), 0 all passed."""
        statuses = [self.rows.get(c.id, {}).get("status") for c in self.selected]
        if any(s in ("infrastructure", None) for s in statuses):
            return 3
        return 0 if all(s == "passed" for s in statuses) else 1


def select(cells: Sequence[Cell], only: Sequence[str]) -> list[Cell]:
    """The cells ``--only`` names (an id or a unique prefix of one of at least 4 digits)."""
    if not only:
        return list(cells)
    chosen: dict[str, Cell] = {}
    for raw in only:
        key = raw.strip()
        match = [c for c in cells if c.id == key or (len(key) >= 4 and c.id.startswith(key))]
        if len(match) != 1:
            why = "no cell" if not match else f"{len(match)} cells match"
            raise ConfigError(f"--only {key!r}: {why} in this campaign ({len(cells)} cells; "
                              "their ids are the cell column of results.csv)")
        chosen[match[0].id] = match[0]
    return [c for c in cells if c.id in chosen]


def run_campaign(path: str | Path, out_dir: str | Path, *, make_seam: Callable[[], Seam],
                 only: Sequence[str] = (), retries: int | None = None,
                 progress: ProgressFn | None = None, command: str = "",
                 on_start: Callable[[CampaignResult], None] | None = None) -> CampaignResult:
    """Run (or resume) the campaign at ``path`` into ``out_dir``."""
    campaign = load_campaign(path)
    cells = expand(campaign, code_version())
    selected = select(cells, only)
    out = prepare_out_dir(out_dir)
    with OutDirLock(out):
        rows = load_finished(out, cells)
        todo = [c for c in selected if only or c.id not in rows]
        result = CampaignResult(cells=cells, selected=selected, rows=rows, ran=len(todo),
                                skipped=len(selected) - len(todo))
        by_id = {c.id: c for c in cells}
        seam = make_seam() if todo else None
        result.executor = (seam.description if seam is not None
                           else "no executor (every run had finished)")
        if on_start is not None:
            on_start(result)

        def done(outcome: Outcome) -> None:
            cell = by_id[outcome.key]
            if outcome.value is not None:
                row = dict(outcome.value)
            else:
                row = {"passed": False, "message": outcome.error, "worker": "",
                       "status": "infrastructure" if outcome.infrastructure else "error",
                       "metrics": {}}
            row["attempts"] = outcome.attempts
            rows[cell.id] = save_run(out, cell, row)

        try:
            if seam is not None:
                if isinstance(seam, PoolSeam):
                    warm_up(todo[0].task.build())
                tasks = [Task(c.id, run_cell, (c.task,)) for c in todo]
                run_tasks(seam, tasks, retries=campaign.retries if retries is None else retries,
                          on_done=done, progress=progress,
                          failed=lambda o: o.value is None or not o.value.get("passed"))
        finally:
            ignore_signals()  # the tables of what ran are written whole
            flat = table_rows(cells, rows)
            write_tables(out, flat, name=campaign.name)
            text = write_summary(cells, rows, name=campaign.name, command=command,
                                 campaign_file=str(path), out_dir=str(out_dir),
                                 executor=result.executor)
            with atomic_file(out / "summary.md") as handle:
                handle.write(text.encode("utf-8"))
    return result


__all__ = ["CampaignResult", "run_campaign", "select", "worker_name"]
