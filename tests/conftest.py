"""Project-wide fixtures: virtual-bus leak check, free TCP ports, an embedded CAN hub."""

from __future__ import annotations

import os
import socket
import sys
from typing import TYPE_CHECKING

if os.environ.get("HIL_IN_VM"):
    # python-can's can.io imports asammdf (and pandas) whenever it is installed: seconds in the
    # emulated CI VM, where no test writes .mf4 (hil's own entry point does the same unless a
    # command names an .mf4)
    sys.modules.setdefault("asammdf", None)  # type: ignore[arg-type]

import can.interfaces.virtual
import pytest
from hilcli import run_hil

from hil.link.hub import EmbeddedHub

pytest_plugins = ["pytester"]
"""The plugin tests (tests/testing, tests/response) run inner pytest sessions."""

if TYPE_CHECKING:
    import subprocess
    from collections.abc import Callable, Iterator

    from hilcli import HilCli


@pytest.fixture(autouse=True)
def _no_virtual_channel_leak() -> Iterator[None]:
    """Fail a test that leaves a python-can ``virtual`` bus open (python-can's conftest)."""
    before = set(can.interfaces.virtual.channels)
    yield
    with can.interfaces.virtual.channels_lock:
        leaked = set(can.interfaces.virtual.channels) - before
    assert not leaked, f"virtual CAN channels left open (call bus.shutdown()): {sorted(leaked)}"


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@pytest.fixture
def free_port() -> Callable[[], int]:
    """Factory returning a TCP port on 127.0.0.1 that was free a moment ago."""
    return _free_port


@pytest.fixture(scope="session")
def hub() -> Iterator[str]:
    """An embedded python-can-remote hub for the whole session; yields its channel URL."""
    with EmbeddedHub() as running:
        yield running.channel


@pytest.fixture
def fresh_hub() -> Iterator[str]:
    """A hub of the test's own (no traffic from other tests); yields its channel URL."""
    with EmbeddedHub() as running:
        yield running.channel


@pytest.fixture
def hil_cli(capsys: pytest.CaptureFixture[str]) -> HilCli:
    """The real `hil` command line in this process: ``hil_cli("replay", ...)`` returns a
    ``CompletedProcess`` (exit code, captured stdout and stderr)."""

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return run_hil(capsys, *args)

    return run
