"""The docs' fault matrix (docs/guide/faults.md) is what its command prints today
(`hil faults --matrix`)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from .conftest import ROOT

MARK = "<!-- table: hil faults --matrix -->"


@pytest.mark.timeout(300)
def test_docs_matrix_is_the_commands_output() -> None:
    proc = subprocess.run([sys.executable, "-m", "hil.cli.main", "faults", "--matrix"],
                          capture_output=True, text=True, timeout=250, check=False, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    readme = (ROOT / "docs" / "guide" / "faults.md").read_text(encoding="utf-8")
    start = readme.index(MARK)
    table = readme[start:readme.index("\n\n", start)]
    assert proc.stdout.strip() == table.strip()
    # the rows with a latch carry their bound, and each one met it
    latched = [line for line in table.splitlines() if "safe state by" in line]
    assert len(latched) >= 4
    assert all("(bound " in line and ", met)" in line for line in latched)
