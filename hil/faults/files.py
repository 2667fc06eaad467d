"""Fault files: a TOML file of ``[[faults]]`` tables (``--faults FILE``).

Example (``bench_configs/faults/drop_1_in_25.toml``)::

    [[faults]]
    kind = "drop"
    start_s = 0.0
    every = 25
    target = "measurement"
"""

from __future__ import annotations

from pathlib import Path

from hil.errors import ConfigError
from hil.faults.schedule import FaultEntry, parse_entries
from hil.inputs import MAX_FAULT_FILE_BYTES, read_toml

MAX_FILE_BYTES = MAX_FAULT_FILE_BYTES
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
    data = read_toml(path, "fault file", MAX_FILE_BYTES)
    extra = sorted(set(data) - {"faults"})
    if extra:
        raise ConfigError(f"{path}: unknown key(s) {', '.join(extra)}: a fault file holds "
                          "only [[faults]] tables")
    return parse_entries(data.get("faults", []), f"{path}: faults")
