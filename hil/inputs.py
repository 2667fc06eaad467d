"""Reading the files a user names: regular files only, TOML inputs with a size cap.

Every input file the bench reads goes through here: the config (:data:`MAX_TOML_BYTES`),
the scenario file it names, fault files (:data:`MAX_FAULT_FILE_BYTES`), and recordings
given as input (no cap: they are streamed, :func:`require_regular`). A path that is not a
regular file (``/dev/zero``, a FIFO, a directory, a terminal) is refused before a byte is
read, so nothing hangs and nothing reads until memory runs out; the open itself is
non-blocking (a FIFO without a writer would block a plain ``open``). Refusals are
:class:`~hil.errors.ConfigError` (exit 2), naming the file and what it was.
"""

from __future__ import annotations

import os
import stat
import tomllib
from pathlib import Path
from typing import Any

from hil.errors import ConfigError

MAX_TOML_BYTES = 1 << 20
"""Largest config, scenario (and campaign) TOML file read: 1 MiB."""
MAX_FAULT_FILE_BYTES = 4 << 20
"""Largest fault file read: 4 MiB (long generated schedules)."""


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def require_regular(path: str | Path, what: str) -> Path:
    """``path`` if it names a regular file (symlinks followed), else ConfigError.

    Examples
    --------
    >>> require_regular("/dev/zero", "recording")
    Traceback (most recent call last):
    ...
    hil.errors.ConfigError: /dev/zero: recording is a character device, not a regular file
    """
    path = Path(path)
    try:
        mode = path.stat().st_mode
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read {what}: {exc.strerror or exc}") from exc
    if not stat.S_ISREG(mode):
        raise ConfigError(f"{path}: {what} is {_kind(mode)}, not a regular file")
    return path


def read_capped(path: str | Path, what: str, limit: int) -> bytes:
    """The bytes of regular file ``path``, at most ``limit`` of them (ConfigError beyond)."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read {what}: {exc.strerror or exc}") from exc
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise ConfigError(f"{path}: {what} is {_kind(mode)}, not a regular file")
        chunks: list[bytes] = []
        size = 0
        while size <= limit:
            chunk = os.read(fd, min(1 << 16, limit + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read {what}: {exc.strerror or exc}") from exc
    finally:
        os.close(fd)
    if size > limit:
        raise ConfigError(f"{path}: {what} larger than {limit} bytes ({limit >> 20} MiB): "
                          "refused")
    return b"".join(chunks)


def read_toml(path: str | Path, what: str, limit: int = MAX_TOML_BYTES) -> dict[str, Any]:
    """Parse TOML file ``path`` (regular, at most ``limit`` bytes, UTF-8, no NUL).

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as f:
    ...     _ = f.write("a = 1")
    >>> read_toml(f.name, "config")
    {'a': 1}
    >>> read_toml(f.name, "config", limit=2)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    hil.errors.ConfigError: ...: config larger than 2 bytes (0 MiB): refused
    """
    raw = read_capped(path, what, limit)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{path}: {what} is not UTF-8 text (byte {raw[exc.start]:#04x} at offset "
            f"{exc.start}): a TOML text file is expected") from None
    if "\x00" in text:
        raise ConfigError(f"{path}: {what} contains NUL bytes: a binary file, not TOML")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
