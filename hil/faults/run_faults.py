"""A finished run's fault section: what ``hil simulate`` and a campaign cell add to
``metrics.json`` for a config with a fault schedule, and the ending the faults explain."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from hil.ending import EndReason
from hil.faults.latch import run_latch
from hil.faults.report import Latch, fault_section, latch_caused_by_fault
from hil.plant import layout
from hil.store.records import TableColumns

if TYPE_CHECKING:
    from collections.abc import Mapping

    from hil.config import BenchConfig
    from hil.store.records import Table


def add_fault_section(metrics: dict[str, Any], config: BenchConfig,
                      rows: Table, samples: Table, *,
                      link_faults: Mapping[str, Any] | None, physical: Any,
                      watchdog_step: int, interrupted: bool = False,
                      ) -> tuple[Latch | None, list[dict[str, Any]], EndReason | None]:
    """Add ``fault_schedule`` and ``faults`` to ``metrics`` (and ``ended_by`` when the
    faults explain the ending) for a run of ``config`` with a fault schedule.

    Returns the run's first latch, the fault section and the ending the faults explain:
    FAULT_LATCH when a scheduled fault caused the latch, WATCHDOG when the watchdog
    tripped otherwise, None when neither (or the run was interrupted).
    """
    latch = run_latch(config, TableColumns(rows, layout.ROW_FIELDS), watchdog_step,
                      TableColumns(samples, layout.SAMPLE_FIELDS))
    section = fault_section(config.faults, link_faults or {},
                            run_end_s=metrics["sim_time_s"], latch=latch,
                            period_s=config.control_period,
                            missed_command=config.safety.missed_command.value,
                            physical=physical)
    metrics["fault_schedule"] = config.faults.as_list()
    metrics["faults"] = section
    ended_by: EndReason | None = None
    if not interrupted:
        if latch is not None and latch_caused_by_fault(section):
            ended_by = EndReason.FAULT_LATCH
        elif watchdog_step >= 0:
            ended_by = EndReason.WATCHDOG
    if ended_by is not None:
        metrics["ended_by"] = ended_by.value
    return latch, section, ended_by
