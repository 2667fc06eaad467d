"""A private network namespace for the tests that run python-can's ``udp_multicast``.

udp_multicast never runs in the main namespace here (its packets would leave on eth0): a
test runs its command under ``unshare -n`` with only the loopback up and multicast routed
on it (:data:`SETUP`). :data:`needs_netns` skips a test where no such namespace can be made
(not root, no user namespaces, no ``ip``); the check runs once per session.
"""

from __future__ import annotations

import functools
import shutil
import subprocess
import sys
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from pathlib import Path

SETUP = "ip link set lo up && ip route add 224.0.0.0/4 dev lo"
"""Inside the namespace: the loopback up, multicast routed on it."""


@functools.cache
def netns_possible() -> bool:
    """Whether ``unshare -n`` with :data:`SETUP` works on this machine."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    try:
        proc = subprocess.run(["unshare", "-n", "sh", "-c", SETUP], capture_output=True,
                              timeout=20, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return proc.returncode == 0


needs_netns = pytest.mark.skipif(not netns_possible(),
                                 reason="no private network namespace (unshare -n) here")
"""Mark for a test (or ``pytestmark``) that runs :func:`run_python_in_netns`."""


def run_python_in_netns(*args: str, timeout: float = 300.0, cwd: Path | None = None
                        ) -> subprocess.CompletedProcess[str]:
    """``python ARGS...`` (this interpreter) in a fresh private namespace; text output."""
    cmd = ["unshare", "-n", "sh", "-c", SETUP + ' && exec "$@"', "sh", sys.executable, *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False,
                          cwd=cwd)


def run_hil_in_netns(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    """``hil ARGS...`` in a fresh private namespace."""
    return run_python_in_netns("-m", "hil.cli.main", *args, timeout=timeout)
