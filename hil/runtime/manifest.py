"""``manifest.json`` of a run folder: what ran, with what, from which code.

Written when a run starts (so even a run killed outright leaves it) and rewritten
when it ends, with ``ended_by`` (:class:`~hil.ending.EndReason`).
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hil import __version__
from hil.errors import ConfigError
from hil.link.catalogue import default_dbc_path
from hil.link.e2e import check_e2e_key
from hil.store.files import jsonable, write_json

if TYPE_CHECKING:
    from collections.abc import Sequence

    from hil.config import BenchConfig
    from hil.ending import EndReason
    from hil.link.codec import Codec
    from hil.link.receiver import LinkStats

MANIFEST_NAME = "manifest.json"


def recording_e2e_key(recording: str | Path, given: int | None = None, *,
                      default: int = 0) -> int:
    """The E2E key to decode ``recording`` with: ``given`` (``--e2e-key``) when set, else
    ``e2e_key`` of the ``manifest.json`` next to it (a ``hil bench --out OUT --log
    OUT/bus.asc`` run), else ``default`` (0: the DBC as written)."""
    if given is not None:
        return given
    manifest = Path(recording).parent / MANIFEST_NAME
    if not manifest.is_file():
        return default
    try:
        key = json.loads(manifest.read_text(encoding="utf-8")).get("e2e_key")
    except (OSError, ValueError, AttributeError):
        return default
    try:
        return check_e2e_key(key)
    except ValueError:  # absent (None) or not a key: the manifest does not say
        return default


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


WRONG_KEY = ("every frame failed its E2E check: wrong --e2e-key? the run's key is in its "
             "manifest.json")
"""What a tool says when a recording or bus decodes to nothing but CRC failures."""


def check_e2e_key_fits(source: object, stats: LinkStats, codec: Codec) -> None:
    """Refuse (ConfigError, exit 2) a source whose E2E-protected frames all failed their
    CRC: decoded with another run's key, it would otherwise give a silently empty result.

    Raises
    ------
    ConfigError
        CRC failures and not one protected frame that passed.
    """
    passed = sum(stats.frames.get(name, 0) for name in codec.e2e)
    if stats.crc_errors and not passed:
        raise ConfigError(f"{source}: {stats.crc_errors} protected frames decoded with E2E "
                          f"key {codec.e2e_key}, none passed: {WRONG_KEY}")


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
            "e2e_key": config.bus.e2e_key,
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
