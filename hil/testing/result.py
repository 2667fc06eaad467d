"""What one bench run under the plugin produced: trace, metrics, timing, drive reactions."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.testing import checks

if TYPE_CHECKING:
    from collections.abc import Mapping
    from pathlib import Path

    from numpy.typing import NDArray

RUNNING_STATES = ("OPERATION_ENABLED", "QUICK_STOP_ACTIVE")
"""Drive states in which the firmware drives the inverter."""


@dataclass(frozen=True, slots=True)
class BenchRun:
    """One run: everything a test asserts on, loaded from the run's folder.

    ===================  ==========================================================
    ``name``             the run's name (its folder under the test's artefacts)
    ``mode``             ``"offline"``, ``"lockstep"`` or ``"realtime"``
    ``artifacts``        the run's folder (metrics.json, trace.npz, drive.json, ...)
    ``trace``            trace.npz columns by name, one value per control step (SI)
    ``metrics``          metrics.json
    ``timing``           timing.json (None offline: no bus, no deadlines)
    ``drive``            drive.json: state transitions, moves executed, late moves
    ``exit_code``        the run command's exit code (0 ok, 1 a check failed)
    ===================  ==========================================================
    """

    name: str
    mode: str
    artifacts: Path
    trace: Mapping[str, NDArray[Any]]
    metrics: dict[str, Any]
    timing: dict[str, Any] | None
    drive: dict[str, Any] = field(default_factory=dict)
    exit_code: int = 0

    @classmethod
    def load(cls, out: Path, *, name: str, mode: str, exit_code: int = 0) -> BenchRun:
        """Read a run folder written by ``hil simulate`` / ``hil bench``."""
        with np.load(out / "trace.npz") as data:
            trace = {key: data[key] for key in data.files}
        metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
        timing_path = out / "timing.json"
        timing = (json.loads(timing_path.read_text(encoding="utf-8"))
                  if timing_path.exists() else None)
        drive_path = out / "drive.json"
        drive = (json.loads(drive_path.read_text(encoding="utf-8"))
                 if drive_path.exists() else {})
        return cls(name=name, mode=mode, artifacts=out, trace=trace, metrics=metrics,
                   timing=timing, drive=drive, exit_code=exit_code)

    # ---------------------------------------------------------------- signals
    def signal(self, name: str) -> NDArray[np.float64]:
        """A trace column or a derived signal (see :mod:`hil.testing.checks`), SI."""
        tr = self.trace
        if name == "position_error":
            return np.asarray(tr["theta_ref"] - tr["theta"], dtype=np.float64)
        if name == "speed_error":
            return np.asarray(tr["omega_ref"] - tr["omega"], dtype=np.float64)
        if name == "current":
            return np.asarray(np.hypot(tr["i_d"], tr["i_q"]), dtype=np.float64)
        if name == "load_estimate_error":
            return np.asarray(tr["t_load_hat"] - tr["t_load"], dtype=np.float64)
        if name not in tr:
            known = ", ".join(sorted([*tr, "position_error", "speed_error", "current",
                                      "load_estimate_error"]))
            raise KeyError(f"no signal {name!r} in this run; known: {known}")
        return np.asarray(tr[name], dtype=np.float64)

    def at(self, name: str, t: float) -> float:
        """``signal(name)`` at the last control step at or before ``t`` (s)."""
        times = self.signal("t")
        i = max(0, int(np.searchsorted(times, t + 1e-12, side="right")) - 1)
        return float(self.signal(name)[i])

    # ------------------------------------------------------------ drive state
    @property
    def transitions(self) -> list[dict[str, Any]]:
        """Drive state changes: ``{"step", "t_s", "from", "to", "cause"}``, in order."""
        return list(self.drive.get("transitions", []))

    @property
    def fault_reactions(self) -> list[dict[str, Any]]:
        """How the drive and the plant reacted to faults: the drive's transitions into
        FAULT, QUICK_STOP_ACTIVE or SWITCH_ON_DISABLED and the plant's watchdog trip."""
        out = [tr for tr in self.transitions
               if tr["to"] in ("FAULT", "QUICK_STOP_ACTIVE", "SWITCH_ON_DISABLED")
               and tr["from"] != "NOT_READY_TO_SWITCH_ON"]
        if self.timing is not None and self.timing.get("watchdog_tick", -1) not in (-1, None):
            tick = int(self.timing["watchdog_tick"])
            out.append({"step": tick, "t_s": tick * self._period(), "from": "plant",
                        "to": "SAFE_STATE", "cause": "plant watchdog: no command"})
        return out

    def _period(self) -> float:
        t = self.signal("t")
        return float(t[1] - t[0]) if t.size > 1 else 0.0

    def state_at(self, t: float) -> str:
        """The drive state in force at time ``t`` (s)."""
        state = str(self.drive.get("initial_state", "SWITCH_ON_DISABLED"))
        for tr in self.transitions:
            if tr["t_s"] <= t + 1e-12:
                state = tr["to"]
        return state

    def safe_state_time(self, after: float) -> float | None:
        """First time >= ``after`` at which the drive stopped driving the inverter, or the
        plant latched its safe state (None: never)."""
        times: list[float] = []
        if self.state_at(after) not in RUNNING_STATES:
            times.append(after)
        times += [tr["t_s"] for tr in self.transitions
                  if tr["t_s"] >= after - 1e-12 and tr["to"] not in RUNNING_STATES]
        times += [r["t_s"] for r in self.fault_reactions
                  if r["to"] == "SAFE_STATE" and r["t_s"] >= after - 1e-12]
        return min(times) if times else None

    def drive_summary(self) -> str:
        """One line: final state and the transitions."""
        steps = ", ".join(f"{tr['to']} at {tr['t_s']:.4f} s ({tr['cause']})"
                          for tr in self.transitions) or "no transitions"
        return f"final state {self.drive.get('state', '?')}; {steps}"

    # ------------------------------------------------------------- the checks
    def stays_within(self, signal: str, **kwargs: Any) -> BenchRun:
        """:func:`hil.testing.checks.stays_within`; returns the run (chainable)."""
        checks.stays_within(self, signal, **kwargs)
        return self

    def settles_within(self, signal: str, **kwargs: Any) -> BenchRun:
        """:func:`hil.testing.checks.settles_within`."""
        checks.settles_within(self, signal, **kwargs)
        return self

    def overshoot_below(self, signal: str, **kwargs: Any) -> BenchRun:
        """:func:`hil.testing.checks.overshoot_below`."""
        checks.overshoot_below(self, signal, **kwargs)
        return self

    def reaches_safe_state_within(self, seconds: float, *, after: float) -> BenchRun:
        """:func:`hil.testing.checks.reaches_safe_state_within`."""
        checks.reaches_safe_state_within(self, seconds, after=after)
        return self

    def no_deadline_misses(self) -> BenchRun:
        """:func:`hil.testing.checks.no_deadline_misses`."""
        checks.no_deadline_misses(self)
        return self

    def metric_below(self, key: str, limit: float) -> BenchRun:
        """:func:`hil.testing.checks.metric_below`."""
        checks.metric_below(self, key, limit)
        return self
