"""One exception hierarchy for the bench (python-can's CanError style).

Exit codes (docs/design/spec.md §5): ConfigError -> 2, TransportError -> 3, CheckFailedError -> 1.
"""

from __future__ import annotations


class BenchError(Exception):
    """Base class of every error the bench raises on purpose."""

    exit_code = 1


class ConfigError(BenchError):
    """Bad usage, configuration or input file (exit code 2)."""

    exit_code = 2


class TransportError(BenchError):
    """Bus, transport or peer failure (exit code 3)."""

    exit_code = 3


class DiskFullError(TransportError):
    """An output could not be written: no space left or the file-size limit (exit code 3)."""


class DeadlineMissedError(BenchError):
    """A real-time deadline was missed where that is fatal."""

    exit_code = 1


class CheckFailedError(BenchError):
    """The run completed but a check failed (timing, tracking, replay)."""

    exit_code = 1
