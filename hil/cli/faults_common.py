"""What `hil simulate` and `hil bench` share about fault runs: the plant's latch, exit codes."""

from __future__ import annotations

import sys
from typing import Any

from hil.faults.latch import run_latch, watchdog_latch
from hil.faults.report import latch_caused_by_fault, latch_met_bounds

__all__ = ["fault_latch_exit", "run_latch", "section_latch_s", "watchdog_latch"]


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


def section_latch_s(section: list[dict[str, Any]]) -> float:
    """When the latch of a faults section happened, s (0 if none)."""
    times = [i["safe_state_at_s"] for i in section if i["safe_state_at_s"] is not None]
    return min(times) if times else 0.0
