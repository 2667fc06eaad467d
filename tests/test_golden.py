"""Golden fingerprints: every shipped config, 20 ms offline and in lockstep through the real
``hil`` command, against ``tests/golden/`` (made by ``scripts/golden.py`` on purpose).

A change of any result shows here: a metric (6 significant digits) or an array's bytes. The
metrics always decide; the arrays' hashes decide under the numpy version that made the
files (a different numpy build may move bits without changing a result to 6 digits, which
is then reported as a warning). Regenerate with ``python scripts/golden.py`` and say why
in the commit message.
"""

from __future__ import annotations

import importlib.util
import json
import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest

if TYPE_CHECKING:
    from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]


def _golden_script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("golden_script", ROOT / "scripts" / "golden.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


GOLDEN = _golden_script()
CONFIGS = GOLDEN.shipped_configs()


def test_every_shipped_config_has_a_golden_file_and_nothing_else_does() -> None:
    assert CONFIGS, "no shipped configs found"
    stored = {p.stem for p in (ROOT / "tests" / "golden").glob("*.json")}
    assert stored == {c.stem for c in CONFIGS}


def _compare(config: Path, mode: str, tmp_path: Path) -> None:
    stored: dict[str, Any] = json.loads(GOLDEN.golden_path(config).read_text(encoding="utf-8"))
    assert stored["duration_s"] == GOLDEN.DURATION_S
    actual = GOLDEN.run(config, mode, tmp_path / mode)
    expected = stored[mode]
    assert actual["metrics"] == expected["metrics"], "\n".join(
        GOLDEN.differences(expected, actual))
    changed = GOLDEN.differences(expected, actual)
    if stored["numpy"] == np.__version__:
        assert not changed, "\n".join(changed)
    elif changed:
        warnings.warn(f"{config.stem} {mode}: numpy {np.__version__} (golden: "
                      f"{stored['numpy']}) moved bits, metrics the same: {changed}",
                      stacklevel=1)
    assert len(actual["arrays"]) == len(expected["arrays"]) > 0


@pytest.mark.parametrize("config", CONFIGS, ids=[c.stem for c in CONFIGS])
def test_offline_matches_its_golden_fingerprint(config: Path, tmp_path: Path) -> None:
    _compare(config, "offline", tmp_path)


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("config", CONFIGS, ids=[c.stem for c in CONFIGS])
def test_lockstep_matches_its_golden_fingerprint(config: Path, tmp_path: Path) -> None:
    _compare(config, "lockstep", tmp_path)
