"""Per-step records kept by the firmware side of a run (its own log, not telemetry)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from firmware_model.signals import FirmwareLog


@dataclass(slots=True)
class FirmwareRecord:
    """The firmware's log, one entry per step, plus the wall time of each step (ns)."""

    theta_ref: list[float] = field(default_factory=list)
    omega_ref: list[float] = field(default_factory=list)
    theta_hat: list[float] = field(default_factory=list)
    omega_hat: list[float] = field(default_factory=list)
    t_load_hat: list[float] = field(default_factory=list)
    cost: list[float] = field(default_factory=list)
    step_ns: list[int] = field(default_factory=list)

    def append(self, log: FirmwareLog, step_ns: int) -> None:
        """Add the log of one firmware step and its wall time (ns)."""
        self.theta_ref.append(log.theta_ref)
        self.omega_ref.append(log.omega_ref)
        self.theta_hat.append(log.theta_hat)
        self.omega_hat.append(log.omega_hat)
        self.t_load_hat.append(log.t_load_hat)
        self.cost.append(log.cost)
        self.step_ns.append(step_ns)

    def __len__(self) -> int:
        return len(self.theta_ref)
