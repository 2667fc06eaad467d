"""Fault files: a TOML file of ``[[faults]]`` tables (``--faults FILE``).

Example (``bench_configs/faults/drop_1_in_25.toml``)::

    [[faults]]
    kind = "drop"
    start_s = 0.0
    every = 25
    target = "measurement"
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from hil.errors import ConfigError
from hil.faults.schedule import FaultEntry, parse_entries

MAX_FILE_BYTES = 4 * 1024 * 1024
"""Fault files larger than this are refused before parsing."""


def load_fault_file(path: str | Path) -> tuple[FaultEntry, ...]:
    """Read and validate a fault file.

    Raises
    ------
    ConfigError
        Unreadable, too large, not UTF-8, not TOML, keys other than ``faults``, or an
        invalid entry.
    """
    path = Path(path)
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise ConfigError(f"{path}: fault file larger than {MAX_FILE_BYTES} bytes")
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read fault file: {exc.strerror or exc}") from exc
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start})") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
    extra = sorted(set(data) - {"faults"})
    if extra:
        raise ConfigError(f"{path}: unknown key(s) {', '.join(extra)}: a fault file holds "
                          "only [[faults]] tables")
    return parse_entries(data.get("faults", []), f"{path}: faults")
