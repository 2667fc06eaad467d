"""The README and the docs' pages keep the promises the project makes about them.

- every subcommand ``hil --help`` lists has its line in the README's command table;
- the README stays a front page (at most 250 lines: the rest lives in ``docs/``);
- no page, and not the README, sends a reader to a file outside the repository.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
README_MAX_LINES = 250
"""The house rule: what it is, install, the two commands, the commands, configs, links."""


def _subcommands() -> list[str]:
    """The subcommands of the real ``hil`` command, read off its ``--help``."""
    proc = subprocess.run([sys.executable, "-m", "hil.cli.main", "--help"], capture_output=True,
                          text=True, timeout=120, check=False, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    block = proc.stdout.split("COMMAND\n", 1)[1]
    return re.findall(r"^    (\w+)\s", block, flags=re.MULTILINE)


def _readme_command_rows() -> set[str]:
    text = README.read_text(encoding="utf-8")
    section = text.split("\n## Commands\n", 1)[1].split("\n## ", 1)[0]
    return set(re.findall(r"^\| `hil (\w+)", section, flags=re.MULTILINE))


def test_the_readme_command_table_has_every_subcommand() -> None:
    commands = _subcommands()
    assert len(commands) >= 16  # simulate ... faults today; new ones only add to it
    missing = [c for c in commands if c not in _readme_command_rows()]
    assert not missing, f"README.md's command table misses: {missing}"


def test_the_readme_is_a_front_page() -> None:
    lines = README.read_text(encoding="utf-8").count("\n")
    assert lines <= README_MAX_LINES, f"README.md has {lines} lines (at most {README_MAX_LINES})"


def test_no_page_points_outside_the_repository() -> None:
    """The README, the docs, the configs and the code cite the project's own pages only."""
    pages = [README, *(p for p in (ROOT / "docs").rglob("*.md") if "_build" not in p.parts)]
    for folder, pattern in (("bench_configs", "*.toml"), ("hil", "*.py"),
                            ("firmware_model", "*.py"), ("tests", "*.py"),
                            ("benchmarks", "*.py"), ("scripts", "*.py"), ("examples", "*.py")):
        pages += (ROOT / folder).rglob(pattern)
    outside = re.compile(r"\.\./shared|/work/shared|SPEC §")
    bad = [str(p.relative_to(ROOT)) for p in pages
           if p != Path(__file__) and outside.search(p.read_text("utf-8"))]
    assert not bad, f"files citing files outside the repository: {bad}"
