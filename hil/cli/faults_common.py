"""What `hil simulate` and `hil bench` share about fault runs: the plant's latch, exit codes."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING, Any

from hil.faults.report import Latch, latch_caused_by_fault, latch_met_bounds

if TYPE_CHECKING:
    from hil.config import BenchConfig

WATCHDOG_BOUND_EXTRA_PERIODS = 1
"""The watchdog latches ``watchdog_ticks`` periods after the last fresh command; the bound
from a fault's first injection adds one period: the fault may hit the frame right after the
last command the plant applied."""


def watchdog_latch(config: BenchConfig, step: int) -> Latch:
    """The plant watchdog's latch at ``step`` and its stated bound."""
    period = config.control_period
    return Latch(t_s=step * period, cause="plant watchdog (no fresh command)",
                 bound_s=(config.timing.watchdog_ticks + WATCHDOG_BOUND_EXTRA_PERIODS) * period)


def fault_latch_exit(section: list[dict[str, Any]], step: int) -> int:
    """Exit code of a run the plant latched at ``step``: 0 when a scheduled fault caused it
    and the reaction met its bound, else 1 (printing why)."""
    if latch_caused_by_fault(section):
        if latch_met_bounds(section):
            print(f"fault latch at step {step}: safe state within the stated bound",
                  file=sys.stderr)
            return 0
        print(f"error: fault latch at step {step}: the reaction missed its bound",
              file=sys.stderr)
        return 1
    print(f"error: watchdog tripped at step {step} with no scheduled fault to explain it",
          file=sys.stderr)
    return 1
