"""A run's output folder and how its files are written.

Every file is written atomically: into a hidden temporary file next to it, flushed,
then renamed over the target; a failure (disk full, size limit, interrupt) removes
the temporary file, so a run folder never holds half a file or a ``.tmp`` left behind.
A run folder is held by one run at a time (:class:`OutDirLock`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import errno
import fcntl
import json
import math
import os
import zipfile
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from hil.errors import ConfigError, DiskFullError

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator

BLOCK_ROWS = 8192
"""Rows per block when streaming a table into an .npz."""


def prepare_out_dir(out: str | Path, option: str = "--out") -> Path:
    """Create the output directory if needed and check it is writable (ConfigError if not).

    Checked before a run starts, by creating and removing a probe file (permission
    bits alone do not tell: root ignores them, a read-only mount does not).
    """
    path = Path(out)
    if "\x00" in str(out):
        raise ConfigError(f"{option} {out!r}: a path cannot contain NUL bytes")
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{option} {path}: not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(
            f"{option} {path}: cannot create directory: {exc.strerror or exc}") from exc
    if not path.is_dir():
        raise ConfigError(f"{option} {path}: not a directory")
    probe = path / f".hil-probe-{os.getpid()}"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"{option} {path}: not writable: {exc.strerror or exc}") from exc
    return path


def check_output_file(path: Path | None, option: str) -> None:
    """Refuse, before a run, an output file whose folder is missing or not writable."""
    if path is None:
        return
    if "\x00" in str(path):
        raise ConfigError(f"{option} {path!r}: a path cannot contain NUL bytes")
    if path.is_dir():
        raise ConfigError(f"{option} {path}: is a directory, expected a file name")
    parent = path.parent if str(path.parent) else Path()
    if not parent.is_dir():
        raise ConfigError(f"{option} {path}: folder {parent} does not exist")
    prepare_out_dir(parent, option)


LOCK_NAME = ".hil.lock"


class OutDirLock:
    """One run per output folder: ``OUT/.hil.lock`` holds the owner's pid under ``flock``.

    The kernel releases the ``flock`` when its owner dies however it dies (kill -9
    included), so a lock file left behind is recognised as stale and taken over.
    """

    def __init__(self, out: Path) -> None:
        self.path = out / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> None:
        """Take the lock or raise ConfigError naming the running owner."""
        for _ in range(5):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
                    raise ConfigError(f"--out {self.path.parent}: cannot lock: {exc}") from exc
                owner = _read_pid(self.path)
                raise ConfigError(
                    f"--out {self.path.parent}: in use by another run (pid {owner}, lock "
                    f"{self.path}); wait for it or choose another --out") from None
            # the file may have been removed and re-created by its previous owner meanwhile
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            self._fd = fd
            return
        raise ConfigError(f"--out {self.path.parent}: could not take the lock {self.path}")

    def release(self) -> None:
        """Remove the lock file and release the lock (idempotent)."""
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            self.path.unlink()
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> OutDirLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _read_pid(path: Path) -> str:
    try:
        return path.read_text(encoding="ascii").strip() or "?"
    except (OSError, UnicodeDecodeError):
        return "?"


@contextlib.contextmanager
def atomic_file(path: Path, *, durable: bool = True) -> Iterator[IO[bytes]]:
    """Open a hidden temporary file next to ``path``; renamed over it when the block ends.

    On any failure the temporary file is removed and the target left as it was;
    ``ENOSPC``/``EFBIG``/``EDQUOT`` become :class:`DiskFullError` (exit code 3).
    ``durable``: ``fsync`` the file before the rename (survives a crash of the operating
    system); without it the rename alone still never leaves half a file to a reader.
    """
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with tmp.open("wb") as handle:
            yield handle
            if durable:
                handle.flush()
                os.fsync(handle.fileno())
        tmp.replace(path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS:
            raise DiskFullError(f"cannot write {path}: {exc.strerror}") from exc
        raise


DISK_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EFBIG, errno.EDQUOT})
"""Errors that mean the disk (or the file-size limit) is full."""


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


def write_json(path: Path, data: dict[str, Any], *, durable: bool = True) -> None:
    """Write JSON with NaN/inf as null, atomically (write then rename; ``durable`` as
    :func:`atomic_file` has it)."""
    text = json.dumps(_clean(data), indent=2) + "\n"
    with atomic_file(path, durable=durable) as handle:
        handle.write(text.encode("utf-8"))


def jsonable(value: Any) -> Any:
    """Dataclasses, enums, paths and tuples as plain JSON values (for manifest.json)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    return value


def write_npz_streamed(path: Path, steps: int, columns: list[
        tuple[str, Any, Callable[[int], Iterator[np.ndarray[Any, Any]]]]]) -> None:
    """An ``.npz`` (deflated, what ``np.load`` reads) written column by column, block by
    block, atomically: memory stays bounded however many rows."""
    with atomic_file(path) as handle, zipfile.ZipFile(
            handle, mode="w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as archive:
        for name, dtype, blocks in columns:
            header = {"descr": np.lib.format.dtype_to_descr(np.dtype(dtype)),
                      "fortran_order": False, "shape": (steps,)}
            with archive.open(f"{name}.npy", mode="w", force_zip64=True) as member:
                np.lib.format.write_array_header_1_0(member, header)
                written = 0
                for block in blocks(steps):
                    member.write(np.ascontiguousarray(block, dtype=dtype).tobytes())
                    written += block.size
                if written != steps:
                    raise ValueError(f"{path}: column {name} has {written} rows, not {steps}")
