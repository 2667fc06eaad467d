"""`hil shadow` on a real SocketCAN vcan0: passive beside a lockstep bench whose firmware runs
the same config, it agrees on every decision. The run is the session's ``vcan_lockstep_run``
(tests/vcan/conftest.py: the shadow listens before the bench starts; each process start
costs tens of seconds inside the emulated CI VM)."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import pytest

from hil.config import BenchConfig

from .conftest import SHORT_CONFIG

if TYPE_CHECKING:
    from .conftest import VcanLockstepRun

pytestmark = pytest.mark.vcan


@pytest.mark.timeout(1800)  # the first one runs the session's bench, shadow, candump
def test_shadow_on_vcan_agrees_with_the_same_config(vcan_lockstep_run: VcanLockstepRun
                                                    ) -> None:
    run = vcan_lockstep_run
    assert run.returncode == 0, run.stderr
    assert run.shadow_returncode == 0, run.shadow_stderr
    steps = BenchConfig.from_toml(SHORT_CONFIG).steps  # 1200: actuation delay 1, every one
    data = json.loads((run.shadow_out / "shadow.json").read_text(encoding="utf-8"))
    assert data["agreement"] == 1.0
    assert data["frames_compared"] == steps
    assert data["mismatches"] == 0
    assert data["commands_missing"] == 0
    assert data["ended_by"] == "stop"
    assert data["source"]["bus"]["interface"] == "socketcan"
    assert f"agreement 1.000000 over {steps} decisions" in run.shadow_stdout
