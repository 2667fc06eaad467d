"""Project-wide fixtures: virtual-bus leak check, free TCP ports, an embedded CAN hub; the
``serial`` mark.

``serial``: scripts/test.sh runs the host tests on both cores (pytest-xdist), except the
``serial`` ones, which run afterwards one at a time: real-time runs hold wall-clock deadlines,
pacing and watchdogs that a second test beside them would steal the core from. A test is
``serial`` when it says so (``@pytest.mark.serial``) or when its code, or the code of a fixture
of this tree it uses, names real time (``realtime``, as in ``--mode realtime``), unless it is
marked ``not_real_time``: it names real time but runs no real-time loop (a refusal of
``--mode realtime`` options, ``hil check``'s static answer, a shipped config's name offline).
"""

from __future__ import annotations

import functools
import inspect
import os
import socket
import sys
from typing import TYPE_CHECKING

if os.environ.get("HIL_IN_VM"):
    # python-can's can.io imports asammdf (and pandas) whenever it is installed: seconds in the
    # emulated CI VM, where no test writes .mf4 (hil's own entry point does the same unless a
    # command names an .mf4)
    sys.modules.setdefault("asammdf", None)  # type: ignore[arg-type]

from pathlib import Path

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


TESTS = Path(__file__).resolve().parent
REAL_TIME_WORDS = ("realtime", "real_time")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "serial: real time (load-sensitive): scripts/test.sh runs it alone, after the "
        "parallel pass")
    config.addinivalue_line(
        "markers", "not_real_time: names real time but runs no real-time loop (a refusal, a "
        "static check, an offline run of a real-time config): it runs on the parallel pass")


@functools.cache
def _names_real_time(func: Callable[..., object]) -> bool:
    try:
        if TESTS not in Path(inspect.getfile(func)).resolve().parents:
            return False  # a fixture of pytest or of a plugin
        source = inspect.getsource(func)
    except (OSError, TypeError):
        return False
    return any(word in source for word in REAL_TIME_WORDS)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("serial") is not None:
            continue
        if item.get_closest_marker("not_real_time") is not None:
            continue
        funcs: list[Callable[..., object]] = []
        function = getattr(item, "function", None)
        if function is not None:
            funcs.append(function)
        info = getattr(item, "_fixtureinfo", None)
        if info is not None:
            funcs += [d.func for defs in info.name2fixturedefs.values() for d in defs]
        if any(_names_real_time(f) for f in funcs):
            item.add_marker(pytest.mark.serial)


@pytest.fixture(autouse=True)
def _no_virtual_channel_leak() -> Iterator[None]:
    """Fail a test that leaves a python-can ``virtual`` bus open (python-can's conftest)."""
    before = set(can.interfaces.virtual.channels)
    yield
    with can.interfaces.virtual.channels_lock:
        leaked = set(can.interfaces.virtual.channels) - before
    left = sorted(leaked, key=str)
    assert not leaked, f"virtual CAN channels left open (call bus.shutdown()): {left}"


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
