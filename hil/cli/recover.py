"""A `hil bench` run whose own process was killed (kill -9, a crash): found and recovered.

The nodes stream their tables into ``OUT/nodes`` while they run, so a killed orchestrator
leaves them, its ``manifest.json`` (``ended_by`` still null), a stale lock and the space
reserve, but no metrics, timing or trace. :func:`killed_run` recognises such a folder;
``hil bench --recover OUT`` (and ``hil report OUT``) assemble the outputs from what the node
files hold, with ``ended_by = "killed"`` (``completed`` and ``passed`` false), and give
the reserve back. A new run into such a folder is refused, naming that command, so the
recorded steps are never overwritten unseen.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

from hil.errors import ConfigError
from hil.runtime.manifest import MANIFEST_NAME

if TYPE_CHECKING:
    from pathlib import Path

NODES = "nodes"


def killed_run(out: Path) -> dict[str, Any] | None:
    """The manifest of a ``hil bench`` run in ``out`` that never recorded its ending."""
    path = out / MANIFEST_NAME
    if not path.is_file() or not (out / NODES).is_dir():
        return None
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if (not isinstance(manifest, dict) or manifest.get("command") != "bench"
            or manifest.get("ended_by") is not None):
        return None
    return manifest


def refuse_killed(out: Path) -> None:
    """ConfigError (exit 2) when ``out`` holds a killed run's unassembled outputs."""
    if killed_run(out) is not None:
        raise ConfigError(
            f"--out {out}: holds a `hil bench` run that was killed before it wrote its "
            f"outputs (manifest.json has no ending); assemble them with `hil bench "
            f"--recover {out}` (or `hil report {out}`), or choose another --out")


def recorded_argv(manifest: dict[str, Any]) -> list[str]:
    """The ``hil bench ...`` arguments the killed run was started with (after ``bench``)."""
    argv = [str(a) for a in manifest.get("command_line") or []]
    if "bench" not in argv:
        raise ConfigError("manifest.json: no `hil bench` command line to recover the run from")
    return argv[argv.index("bench") + 1:]
