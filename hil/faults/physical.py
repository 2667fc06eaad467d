"""The schedule's sensor, power-stage and mechanical faults, handed to the plant.

The physics lives in the pure plant (:mod:`hil.plant.faults`: one frozen dataclass per
kind, applied at the control instants identically offline and in the plant node); this
module turns the schedule's entries into its :class:`~hil.plant.faults.PlantFaultSchedule`
and says which kinds the plant implements, so a schedule naming one it cannot inject is
refused up front (exit 2) instead of running without it.
"""

from __future__ import annotations

from hil.errors import ConfigError
from hil.faults.schedule import FaultClass, FaultKind, FaultSchedule
from hil.plant.faults import KINDS as PLANT_KINDS
from hil.plant.faults import FaultWindow, PlantFaultSchedule, fault_from_params

AVAILABLE: frozenset[FaultKind] = frozenset(FaultKind(name) for name in PLANT_KINDS)
"""Physical kinds the plant implements (link kinds are always available)."""

_SEEDED = (FaultKind.CURRENT_NOISE, FaultKind.ENCODER_NOISE)


def supported(kind: FaultKind) -> bool:
    """True when ``kind`` can be injected (every link kind; physical ones per the plant)."""
    return kind.fault_class is FaultClass.LINK or kind in AVAILABLE


def check_supported(schedule: FaultSchedule) -> None:
    """Raise ConfigError naming the first entry the plant cannot inject."""
    for entry in schedule.physical:
        if not supported(entry.kind):
            raise ConfigError(
                f"{entry.source}: fault kind {entry.kind.value!r} is not implemented by this "
                "plant (`hil faults --list` shows what is)")
    plant_schedule(schedule, seed=0)  # every parameter the plant's dataclasses accept


def plant_schedule(schedule: FaultSchedule, *, seed: int) -> PlantFaultSchedule:
    """The plant's schedule of ``schedule``'s physical entries (noise faults draw from
    ``seed`` + their index in the schedule).

    Raises
    ------
    ConfigError
        A parameter the plant's fault refuses (named with the entry's source).
    """
    windows = []
    for index, entry in enumerate(schedule.entries):
        if entry.kind.fault_class is FaultClass.LINK:
            continue
        params = dict(entry.params)
        if entry.kind in _SEEDED and "seed" not in params:
            params["seed"] = (seed + index) & 0x7FFF_FFFF
        try:
            fault = fault_from_params(entry.kind.value, params)
        except ValueError as exc:
            raise ConfigError(f"{entry.source}: {exc}") from exc
        windows.append(FaultWindow(fault=fault, start_s=entry.start_s,
                                   duration_s=entry.duration_s))
    return PlantFaultSchedule(windows=tuple(windows))
