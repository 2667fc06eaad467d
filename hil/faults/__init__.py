"""Fault injection on a schedule: the schedule itself (:mod:`hil.faults.schedule`), fault
files (:mod:`hil.faults.files`) and the fault report (:mod:`hil.faults.report`).

Link faults are injected at the sender's edge (:mod:`hil.link.faults`); sensor,
power-stage and mechanical faults act inside the pure plant (:mod:`hil.plant`).
"""

from hil.faults.schedule import (
    KINDS,
    FaultClass,
    FaultEntry,
    FaultKind,
    FaultSchedule,
    Mode,
    parse_cli_fault,
)

__all__ = ["KINDS", "FaultClass", "FaultEntry", "FaultKind", "FaultSchedule", "Mode",
           "parse_cli_fault"]
