"""No module of the bench or the firmware model over 600 lines (issue 25: small modules, one
thing each; a file that grows past it is split, not waved through)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MAX_LINES = 600


def _long_modules() -> dict[str, int]:
    sizes = {}
    for package in ("hil", "firmware_model"):
        for path in sorted((ROOT / package).rglob("*.py")):
            n = len(path.read_text(encoding="utf-8").splitlines())
            if n > MAX_LINES:
                sizes[str(path.relative_to(ROOT))] = n
    return sizes


def test_no_module_is_over_600_lines() -> None:
    assert _long_modules() == {}


def test_the_modules_are_found() -> None:
    # the check above would pass on an empty tree: it must see the packages' modules
    found = [p for pkg in ("hil", "firmware_model") for p in (ROOT / pkg).rglob("*.py")]
    assert len(found) > 100
    assert (ROOT / "hil" / "link" / "codec.py") in found
