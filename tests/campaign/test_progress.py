"""The progress bar a user sees by default: `hil campaign` on a terminal (a pty) draws runs
done / failed / ETA, and its last drawing shows every run done (the bar is redrawn at most
twice a second, by the engine's reports, and once more when it stops)."""

from __future__ import annotations

import os
import pty
import re
import select
import subprocess
from typing import TYPE_CHECKING

import pytest

from tests.campaign.conftest import HIL, ROOT, campaign_text, finished_runs, write_campaign

if TYPE_CHECKING:
    from pathlib import Path

pytestmark = pytest.mark.timeout(600)

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


def run_on_a_terminal(*args: str, timeout: float = 500.0) -> tuple[int, str]:
    """The real `hil` command with its stdout and stderr on a pseudo-terminal."""
    master, slave = pty.openpty()
    env = {**os.environ, "COLUMNS": "120", "LINES": "40", "TERM": "xterm-256color"}
    env.pop("NO_COLOR", None)
    proc = subprocess.Popen([*HIL, *args], stdin=subprocess.DEVNULL, stdout=slave,
                            stderr=slave, cwd=ROOT, env=env)
    os.close(slave)
    chunks: list[bytes] = []
    try:
        while True:
            ready, _, _ = select.select([master], [], [], timeout)
            if not ready:
                proc.kill()
                pytest.fail(f"no output for {timeout} s")
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: every writer of the terminal has closed it
                break
            if not data:
                break
            chunks.append(data)
    finally:
        os.close(master)
        code = proc.wait(timeout=60)
    return code, ANSI.sub("", b"".join(chunks).decode("utf-8", "replace"))


def test_the_bar_draws_every_run_done_on_a_terminal(tmp_path: Path) -> None:
    campaign = write_campaign(tmp_path, campaign_text())
    out = tmp_path / "out"
    code, text = run_on_a_terminal("campaign", str(campaign), "--out", str(out),
                                   "--workers", "2")
    assert code == 0, text
    assert len(finished_runs(out)) == 24
    assert "campaign: 24 runs (0 already finished, 24 to run)" in text
    drawn = re.findall(r"campaign\s.*?(\d+)/24\s+(\d+) failed", text)
    assert drawn, text  # the bar was drawn
    assert drawn[-1] == ("24", "0"), drawn  # its last drawing: every run done, none failed
