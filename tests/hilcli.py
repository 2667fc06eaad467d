"""The real `hil` command line run in the test's own process (no interpreter start-up per
call): exit code and captured output as a ``CompletedProcess``."""

from __future__ import annotations

import subprocess
from collections.abc import Callable
from typing import TYPE_CHECKING, TypeAlias

if TYPE_CHECKING:
    import pytest

HilCli: TypeAlias = Callable[..., subprocess.CompletedProcess[str]]
"""What the ``hil_cli`` fixture gives: ``hil_cli("replay", config, log) -> CompletedProcess``."""


def run_hil(capsys: pytest.CaptureFixture[str], *args: str) -> subprocess.CompletedProcess[str]:
    """``hil *args`` through :func:`hil.cli.main.main`, its stdout/stderr from ``capsys``;
    an argparse rejection (``SystemExit``) is its exit code (2 if it carries none)."""
    from hil.cli.main import main

    capsys.readouterr()
    try:
        code = main(list(args))
    except SystemExit as exc:  # argparse rejects a value
        code = exc.code if isinstance(exc.code, int) else 2
    captured = capsys.readouterr()
    return subprocess.CompletedProcess(list(args), code, captured.out, captured.err)
