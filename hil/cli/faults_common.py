"""What `hil simulate` and `hil bench` share about fault runs: the plant's latch, exit codes."""

from __future__ import annotations

import math
import sys
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.faults.report import Latch, latch_caused_by_fault, latch_met_bounds
from hil.plant.params import LatchCause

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


def run_latch(config: BenchConfig, latch_column: Any, watchdog_step: int) -> Latch | None:
    """The latch a run ended in: the watchdog's (with its bound), or a protection trip of
    the plant (over-current, over-speed, disable request) found in the trace's ``latch``
    column. A trip is checked inside the integration and latches within one control
    period of the crossing (``tests/plant/test_safe_state.py``); from a fault's injection
    it has no stated bound of its own (``bound_s`` null, reported, not judged)."""
    if watchdog_step >= 0:
        return watchdog_latch(config, watchdog_step)
    column = np.asarray(latch_column, dtype=np.int64)
    hit = np.flatnonzero(column != 0)
    if hit.size == 0:
        return None
    k = int(hit[0])
    cause = LatchCause(int(column[k]))
    names = ", ".join((c.name or "").lower().replace("_", "-") for c in LatchCause
                      if c and c in cause) or "latch"
    return Latch(t_s=k * config.control_period, cause=f"plant {names} trip",
                 bound_s=math.inf)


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
