"""`hil shadow` on a real SocketCAN vcan0: passive beside a lockstep bench whose firmware runs
the same config, it agrees on every decision (kept short: ~10x slower inside the CI VM)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.vcan

CONFIG = Path(__file__).resolve().parents[1] / "data" / "vcan_short_mpc.toml"
HIL = [sys.executable, "-m", "hil.cli.main"]
DURATION = "0.01"  # s: 400 steps, a piece of the ramp (actuation delay 1)


@pytest.mark.timeout(1800)  # inside the emulated VM: two interpreter start-ups at ~1 min each
def test_shadow_on_vcan_agrees_with_the_same_config(tmp_path: Path, vcan_channel: str,
                                                    timing_slack: float) -> None:
    shadow = subprocess.Popen(
        # the bench's two nodes start before the first measurement: ~1 min each inside the
        # emulated VM, so the shadow waits (and idles) timing_slack x its defaults
        [*HIL, "shadow", str(CONFIG), "-i", "socketcan", "-c", vcan_channel,
         "--out", str(tmp_path / "shadow"), "--peer-timeout", repr(60.0 * timing_slack),
         "--idle-timeout", repr(5.0 * timing_slack)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert shadow.stderr is not None
        line = shadow.stderr.readline()  # printed once its socket is bound
        assert "listening on socketcan" in line, line
        bench = subprocess.run(
            [*HIL, "bench", str(CONFIG), "--out", str(tmp_path / "bench"), "-i", "socketcan",
             "-c", vcan_channel, "--no-progress", "--no-plots", "--duration", DURATION],
            capture_output=True, text=True, timeout=120 * timing_slack, check=False)
        assert bench.returncode == 0, bench.stderr
        out, err = shadow.communicate(timeout=60 * timing_slack)
    finally:
        if shadow.poll() is None:
            shadow.kill()
            shadow.wait()
    assert shadow.returncode == 0, err
    data = json.loads((tmp_path / "shadow" / "shadow.json").read_text(encoding="utf-8"))
    assert data["agreement"] == 1.0
    assert data["frames_compared"] == 400
    assert data["mismatches"] == 0
    assert data["commands_missing"] == 0
    assert data["ended_by"] == "stop"
    assert data["source"]["bus"]["interface"] == "socketcan"
    assert "agreement 1.000000 over 400 decisions" in out
