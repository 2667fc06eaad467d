"""The README's command table names every ``hil`` subcommand the real parser offers, and no
other: the subcommands are read from :func:`hil.cli.main.build_parser` (argparse), not
from a list kept beside the table."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from hil.cli.main import build_parser

README = Path(__file__).resolve().parents[2] / "README.md"


def _parser_subcommands() -> set[str]:
    actions = [a for a in build_parser()._actions  # argparse: no public API for this
               if isinstance(a, argparse._SubParsersAction)]
    assert len(actions) == 1
    return set(actions[0].choices)


def _table_subcommands(text: str) -> set[str]:
    """The ``hil NAME`` of the first column of the table whose header is ``| command |``."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines)
                 if re.match(r"^\|\s*command\s*\|", line))
    names: set[str] = set()
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        first = line.split("|")[1]
        names.update(re.findall(r"`hil ([a-z][a-z0-9-]*)", first))
    return names


def test_the_table_reader_reads_a_table() -> None:
    text = ("intro\n| command | what |\n|---|---|\n| `hil a X` / `hil b-c Y` | two |\n"
            "| `hil d` | one |\n\n| `hil e` | another table |\n")
    assert _table_subcommands(text) == {"a", "b-c", "d"}


def test_readme_command_table_lists_every_subcommand() -> None:
    offered = _parser_subcommands()
    assert {"simulate", "bench", "replay"} <= offered  # the parser was read at all
    listed = _table_subcommands(README.read_text(encoding="utf-8"))
    assert not offered - listed, f"README command table misses: {sorted(offered - listed)}"
    assert not listed - offered, f"README command table names no such command: "\
        f"{sorted(listed - offered)}"
