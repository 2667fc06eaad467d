"""``hil report CAMPAIGN_DIR``: a campaign's ``summary.md`` as one HTML page.

The page is the summary (counts, the pass matrix, the worst cases, the command that
reproduces a run, every run with its axes and worker), each cell linked to its run folder
``runs/<cell>/`` (``row.json``, ``metrics.json``, ``trace.npz``: ``hil report
DIR/runs/<cell> --out R`` draws that run).
"""

from __future__ import annotations

import html
from typing import TYPE_CHECKING

from markdown_it import MarkdownIt

from hil.errors import ConfigError
from hil.store.files import atomic_file

if TYPE_CHECKING:
    from pathlib import Path

MARKERS = ("summary.md", "results.jsonl")
"""The files that make a folder a campaign's ``--out``."""

STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em; max-width: 100em; }
table { border-collapse: collapse; margin: 1em 0; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left; }
th { background: #f0f0f0; }
code, pre { background: #f6f6f6; }
"""


def is_campaign_dir(path: Path) -> bool:
    """Whether ``path`` is a campaign's output folder."""
    return path.is_dir() and all((path / name).is_file() for name in MARKERS)


def write_campaign_report(folder: Path, out: Path) -> Path:
    """``out/index.html`` of the campaign in ``folder`` (links relative to ``out``)."""
    try:
        text = (folder / "summary.md").read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{folder}/summary.md: unreadable: {exc}") from exc
    if out.resolve() != folder.resolve():
        # links are written relative to the campaign folder: point them there
        prefix = _relative(folder, out)
        text = text.replace("](runs/", f"]({prefix}runs/")
    body = MarkdownIt("commonmark", {"html": False}).enable("table").render(text)
    title = text.splitlines()[0].lstrip("# ").strip() if text else "Campaign"
    page = (f"<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>"
            f"{html.escape(title)}</title><style>{STYLE}</style></head>\n<body>\n{body}"
            "</body></html>\n")
    path = out / "index.html"
    with atomic_file(path) as handle:
        handle.write(page.encode("utf-8"))
    return path


def _relative(folder: Path, out: Path) -> str:
    import os  # noqa: PLC0415

    rel = os.path.relpath(folder.resolve(), out.resolve())
    return "" if rel == "." else rel.rstrip("/") + "/"
