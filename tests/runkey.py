"""The E2E key of a `hil bench` run (its ``manifest.json``), for tests that decode its
frames themselves: ``hil bench`` draws a key per run and folds it into every DataID."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pathlib import Path


def run_key(run: Path) -> int:
    """``e2e_key`` of ``run/manifest.json`` (an integer 0..65535 for a bench run)."""
    key = json.loads((run / "manifest.json").read_text(encoding="utf-8"))["e2e_key"]
    assert isinstance(key, int), key
    assert 0 <= key <= 0xFFFF, key
    return key
