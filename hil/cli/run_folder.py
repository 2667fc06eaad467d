"""What `hil simulate` and `hil bench` share about their run folder: its lock, its
manifest, a space reserve for the outputs, and how the run's ending is reported."""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import shutil
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from hil.cli.recover import refuse_killed
from hil.errors import ConfigError, DiskFullError
from hil.runtime.manifest import Manifest
from hil.store.files import DISK_FULL_ERRNOS, LOCK_NAME, OutDirLock, prepare_out_dir

if TYPE_CHECKING:
    import argparse
    from collections.abc import Iterator

    from hil.config import BenchConfig

logger = logging.getLogger(__name__)

RESERVE_NAME = ".hil.reserve"
RESERVE_MAX_BYTES = 64 << 20
"""Space kept aside (half the free space, at most this) so that a run which fills the disk
can still write its outputs: released when the run ends, before the outputs are written."""


class RunFolder:
    """The ``--out`` folder of one run: locked, with a manifest and a space reserve."""

    def __init__(self, out: Path, lock: OutDirLock, manifest: Manifest) -> None:
        self.out = out
        self.lock = lock
        self.manifest = manifest
        self.reserve = out / RESERVE_NAME

    def take_reserve(self) -> None:
        """Set space aside for the outputs (best effort)."""
        try:
            free = shutil.disk_usage(self.out).free
            size = min(RESERVE_MAX_BYTES, free // 2)
            if size <= 0:
                return
            fd = os.open(self.reserve, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            try:
                os.posix_fallocate(fd, 0, size)
            finally:
                os.close(fd)
        except OSError as exc:
            logger.debug("no space reserve: %s", exc)
            self.release_reserve()

    def release_reserve(self) -> None:
        """Give the reserved space back (before writing the outputs)."""
        with contextlib.suppress(OSError):
            self.reserve.unlink()


@contextlib.contextmanager
def run_folder(args: argparse.Namespace, config: BenchConfig, command: str) -> Iterator[
        RunFolder]:
    """Prepare, lock and describe ``args.out`` for one run (ConfigError: exit 2, before it).

    The manifest is written at once and the lock released when the block ends.
    """
    before = _entries(Path(args.out))
    if before is not None and not _lock_held(Path(args.out)):
        # a killed bench's node files are never overwritten unseen (nothing touched yet)
        refuse_killed(Path(args.out))
    out = prepare_out_dir(args.out)
    lock = OutDirLock(out)
    lock.acquire()
    folder = RunFolder(out, lock, Manifest(out, config, command=command))
    try:
        try:
            folder.manifest.write()
        except OSError as exc:
            if exc.errno in DISK_FULL_ERRNOS:
                raise DiskFullError(f"cannot write {folder.manifest.path}: "
                                    f"{exc.strerror}") from exc
            raise
        folder.take_reserve()
        yield folder
    except ConfigError:  # refused before it ran (e.g. the arming interlock): as it was
        folder.release_reserve()
        lock.release()
        _restore(out, before)
        raise
    finally:
        folder.release_reserve()
        lock.release()


def _lock_held(out: Path) -> bool:
    """True while a live process holds ``out``'s run lock (its flock)."""
    try:
        fd = os.open(out / LOCK_NAME, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)  # closing drops a lock taken here
    return False


def _entries(out: Path) -> set[str] | None:
    """The names in ``out`` before a run (None: it did not exist)."""
    try:
        return {p.name for p in out.iterdir()}
    except FileNotFoundError:
        return None
    except OSError:
        return set()


def _restore(out: Path, before: set[str] | None) -> None:
    """Remove what a refused run created in ``out`` (and ``out`` if it created that)."""
    with contextlib.suppress(OSError):
        for path in out.iterdir():
            if before is None or path.name not in before:
                if path.is_dir() and not path.is_symlink():
                    shutil.rmtree(path, ignore_errors=True)
                else:
                    path.unlink(missing_ok=True)
        if before is None:
            out.rmdir()


def report_ending(text: str) -> None:
    """The one line that says how a run ended (stderr)."""
    print(text, file=sys.stderr)
