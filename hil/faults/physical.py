"""Which physical fault kinds (sensor, power stage, mechanics) the plant can inject.

The physics lives in the pure plant (:mod:`hil.plant`); this module only says which kinds
it implements, so a schedule naming one it cannot inject is refused up front (exit 2)
instead of running without it.
"""

from __future__ import annotations

from hil.errors import ConfigError
from hil.faults.schedule import FaultClass, FaultKind, FaultSchedule
from hil.plant.faults import AVAILABLE


def supported(kind: FaultKind) -> bool:
    """True when ``kind`` can be injected (every link kind; physical ones per the plant)."""
    return kind.fault_class is FaultClass.LINK or kind in AVAILABLE


def check_supported(schedule: FaultSchedule) -> None:
    """Raise ConfigError naming the first entry the plant cannot inject yet."""
    for entry in schedule.physical:
        if not supported(entry.kind):
            raise ConfigError(
                f"{entry.source}: fault kind {entry.kind.value!r} is not implemented by this "
                "plant yet (`hil faults --list` shows what is)")
