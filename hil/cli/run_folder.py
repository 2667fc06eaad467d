"""What `hil simulate` and `hil bench` share about their run folder: its lock, its
manifest, a space reserve for the outputs, and how the run's ending is reported."""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import sys
from typing import TYPE_CHECKING

from hil.errors import DiskFullError
from hil.runtime.manifest import Manifest
from hil.store.files import DISK_FULL_ERRNOS, OutDirLock, prepare_out_dir

if TYPE_CHECKING:
    import argparse
    from collections.abc import Iterator
    from pathlib import Path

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
    finally:
        folder.release_reserve()
        lock.release()


def report_ending(text: str) -> None:
    """The one line that says how a run ended (stderr)."""
    print(text, file=sys.stderr)
