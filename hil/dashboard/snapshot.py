"""The dashboard's view at one instant: frozen dataclasses that :func:`render` draws.

Built by :meth:`hil.dashboard.state.DashboardState.snapshot`; every value carries its
age, so the renderer can mark what stopped arriving as stale.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from hil.link.frames import Fault

if TYPE_CHECKING:
    from collections.abc import Mapping

    from hil.link.frames import NodeRole, NodeState
    from hil.link.receiver import LinkStats

TREND_KEYS: tuple[str, ...] = (
    "theta_error", "omega", "omega_ref", "i_d", "i_q", "t_load", "t_load_hat",
    "latency", "compute",
)
"""Signals with a trend line. Units: theta_error rad, omega rad/s, i A, t N*m, latency s,
compute µs."""
class CommandKind(enum.Enum):
    """Which command stream the firmware sends."""

    NONE = "none"
    GATE = "gate"
    PWM = "pwm"


@dataclass(frozen=True, slots=True)
class Reading:
    """A value with its age (s); never received: ``value`` NaN and ``age`` inf."""

    value: float = math.nan
    age: float = math.inf
    stale: bool = True

    @property
    def seen(self) -> bool:
        """True once the value has been received at least once."""
        return not math.isinf(self.age)


@dataclass(frozen=True, slots=True, kw_only=True)
class WindowStats:
    """Order statistics over a rolling window of samples (NaN when empty).

    ``age`` is the time since the last sample (s, dashboard clock), ``stale`` when it
    exceeds ``stale_after``. Units are those of the samples.
    """

    count: int = 0
    total: int = 0
    min: float = math.nan
    p50: float = math.nan
    p99: float = math.nan
    max: float = math.nan
    mean: float = math.nan
    std: float = math.nan
    age: float = math.inf
    stale: bool = True


@dataclass(frozen=True, slots=True, kw_only=True)
class FrameRow:
    """One CAN identifier as seen by the dashboard.

    ============  =====  ==============================================================
    ``name``      -      DBC message name, or ``"?"`` for a foreign identifier
    ``frame_id``  -      11/29-bit identifier
    ``count``     1      frames since start or the last reset
    ``rate_hz``   Hz     frames per second over the rate window (NaN: too few yet)
    ``age``       s      since the last frame (inf: never)
    ``stale``     -      ``age > stale_after``
    ``load``      1      share of the bus (worst-case stuffing); None on a virtual bus
    ============  =====  ==============================================================
    """

    name: str
    frame_id: int
    count: int
    rate_hz: float
    age: float
    stale: bool
    load: float | None


@dataclass(frozen=True, slots=True, kw_only=True)
class NodeStatus:
    """The latest heartbeat of one node (``age`` in s, ``uptime`` in s as it reports)."""

    role: NodeRole
    state: NodeState
    faults: Fault
    uptime: float
    dbc_ok: bool
    age: float
    stale: bool
    beats: int

    @property
    def fault_names(self) -> tuple[str, ...]:
        """Names of the set fault bits, e.g. ``("NO_COMMAND",)``."""
        return tuple(f.name for f in Fault if f is not Fault.NONE and f in self.faults
                     and f.name is not None)


@dataclass(frozen=True, slots=True, kw_only=True)
class DashboardSnapshot:
    """Everything :func:`hil.dashboard.render.render` shows, frozen at one instant.

    Units: rad, rad/s, rad/s^2, N*m, A, s (timing windows), µs (compute time), Hz.
    Errors: ``theta_error = theta_ref - theta``, ``omega_error = omega_ref - omega``,
    ``t_load_error = t_load_hat - t_load``. ``duties`` are fractions 0..1 (FOC).
    ``switching_rate_hz`` counts leg commutations per wall second;
    ``commutations_per_period`` per command frame; ``switching_frequency_hz`` is the
    per-leg switching frequency in simulated time (needs ``control_period``; NaN
    otherwise), as ``metrics.json`` defines it. ``commands_late`` counts commands that
    reached the bus after the next measurement (a missed tick seen from the bus; never in
    lockstep), out of ``commands_answered`` matched to their measurement. ``trends`` hold
    the sparkline samples of :data:`TREND_KEYS`, oldest first. ``backlog`` and ``dropped``
    are the live display's queue depth and frames it had to drop (0 when the state is used
    directly).
    """

    title: str
    node_id: int
    time: float
    elapsed: float
    stale_after: float
    paused: bool = False
    theta: Reading
    theta_ref: Reading
    theta_hat: Reading
    theta_error: Reading
    omega: Reading
    omega_ref: Reading
    omega_hat: Reading
    omega_error: Reading
    alpha_ref: Reading
    t_load: Reading
    t_load_hat: Reading
    t_load_error: Reading
    tracking_paired: bool
    i_d: Reading
    i_q: Reading
    i_a: Reading
    i_b: Reading
    i_c: Reading
    command_kind: CommandKind
    vector: int | None
    duties: tuple[float, float, float] | None
    command_age: float
    command_stale: bool
    switching_rate_hz: float
    commutations_per_period: float
    switching_frequency_hz: float
    compute_us: Reading
    compute: WindowStats
    cost: Reading
    latency: WindowStats
    commands_answered: int = 0
    commands_late: int = 0
    period: WindowStats
    nominal_period: float | None
    link: LinkStats
    frames: tuple[FrameRow, ...]
    frame_rate_hz: float
    bus_load: float | None
    bus_load_best: float | None
    bus_description: str
    nodes: tuple[NodeStatus, ...]
    control: str | None
    control_age: float
    trends: Mapping[str, tuple[float, ...]] = field(default_factory=dict)
    backlog: int = 0
    dropped: int = 0
