"""``manifest.json`` of a run folder: what ran, with what, from which code.

Written when a run starts (so even a run killed outright leaves it) and rewritten
when it ends, with ``ended_by`` (:class:`~hil.ending.EndReason`).
"""

from __future__ import annotations

import hashlib
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hil import __version__
from hil.link.catalogue import default_dbc_path
from hil.store.files import jsonable, write_json

if TYPE_CHECKING:
    from collections.abc import Sequence

    from hil.config import BenchConfig
    from hil.ending import EndReason

MANIFEST_NAME = "manifest.json"


def dbc_sha256() -> str:
    """SHA-256 of the DBC file the bench encodes with (hex)."""
    return hashlib.sha256(default_dbc_path().read_bytes()).hexdigest()


def code_version() -> dict[str, Any]:
    """Package version and, from a git checkout, its commit and whether it was modified."""
    root = Path(__file__).resolve().parents[2]
    info: dict[str, Any] = {"hil": __version__, "git_commit": None, "git_dirty": None}
    if not (root / ".git").exists():
        return info
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"],
                                capture_output=True, text=True, timeout=5, check=True)
        status = subprocess.run(["git", "-C", str(root), "status", "--porcelain",
                                 "--untracked-files=no"],
                                capture_output=True, text=True, timeout=5, check=True)
    except (OSError, subprocess.SubprocessError):
        return info
    info["git_commit"] = commit.stdout.strip()
    info["git_dirty"] = bool(status.stdout.strip())
    return info


class Manifest:
    """The manifest of one run folder; :meth:`write` it at start and at the end."""

    def __init__(self, out: Path, config: BenchConfig, *, command: str,
                 argv: Sequence[str] | None = None, extra: dict[str, Any] | None = None) -> None:
        self.path = out / MANIFEST_NAME
        self.data: dict[str, Any] = {
            "command": command,
            "command_line": list(sys.argv if argv is None else argv),
            "config_file": str(config.path) if config.path is not None else None,
            "config": jsonable(config),
            "seed": config.scenario.seed,
            "steps_planned": config.steps,
            "dbc_sha256": dbc_sha256(),
            "code_version": code_version(),
            "python": sys.version.split()[0],
            "started_unix_s": time.time(),
            "ended_unix_s": None,
            "ended_by": None,
            "steps_completed": None,
            **(extra or {}),
        }

    def write(self) -> None:
        """Write (or rewrite) ``manifest.json`` atomically."""
        write_json(self.path, self.data)

    def finish(self, ended_by: EndReason, steps: int, **extra: Any) -> None:
        """Record how the run ended and rewrite the file."""
        self.data.update(ended_by=ended_by.value, steps_completed=steps,
                         ended_unix_s=time.time(), **extra)
        self.write()
