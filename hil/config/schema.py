"""The bench configuration's sections as frozen dataclasses (SI units unless a name
carries its unit): scenario, timing, link, bus. :class:`hil.config.bench.BenchConfig`
gathers them with the plant's and the firmware's parameters."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from hil.faults.schedule import FaultSchedule
from hil.link.sequence import DEFAULT_MAX_DELTA, DEFAULT_MIN_OK, DEFAULT_RESYNC_SILENCE

if TYPE_CHECKING:
    from pathlib import Path

    from firmware_model.config import Move, PositionMove
    from firmware_model.drive import DriveCommand
    from hil.plant.params import LoadProfile
    from hil.stimuli.stimulus import Stimulus


class BenchMode(enum.Enum):
    """How the plant is paced on the bus."""

    LOCKSTEP = "lockstep"
    """The plant advances one control period per command frame."""
    REALTIME = "realtime"
    """The plant ticks on the wall clock every control_period * time_scale."""


@dataclass(frozen=True, slots=True, kw_only=True)
class ScenarioConfig:
    """The working cycle: duration (s), noise seed, load profile, ramp moves.

    ``source`` is the scenario file it came from (None for an inline ``[scenario]``).
    """

    duration: float
    seed: int
    load: LoadProfile
    moves: tuple[Move | PositionMove, ...]
    commands: tuple[ScenarioCommand, ...] = ()
    """Drive state commands in time order; empty = the drive is enabled at t = 0."""
    faults: FaultSchedule = field(default_factory=FaultSchedule)
    """``[[scenario.faults]]`` (or ``[[faults]]`` in a scenario file): the scenario's own
    fault schedule."""
    source: Path | None = None
    """The scenario file it came from (None: an inline ``[scenario]``)."""
    stimuli: tuple[Stimulus, ...] = ()
    """``[[scenario.stimuli]]`` (or ``[[stimuli]]`` in a scenario file): frequency-response
    stimuli (:mod:`hil.stimuli.stimulus`)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class ScenarioCommand:
    """A drive state command of the scenario: ``command`` at ``at`` (s)."""

    at: float
    command: DriveCommand


@dataclass(frozen=True, slots=True, kw_only=True)
class TimingConfig:
    """Pacing and pass/fail thresholds of a bench run (wall-clock µs where suffixed)."""

    mode: BenchMode = BenchMode.LOCKSTEP
    time_scale: float = 1.0
    actuation_delay_steps: int = 0
    extra_compute_delay_us: float = 0.0
    watchdog_ticks: int = 50
    max_latency_p99_us: float | None = None
    max_period_error_p99_us: float | None = None
    max_deadline_miss_ratio: float = 0.001
    max_frames_lost: int = 0
    max_frames_corrupt: int = 0
    max_latency_p99_period_ratio: float | None = None
    """p99 latency limit as a fraction of the wall period (T * time_scale)."""
    max_tracking_ratio: float | None = None
    """Real time: tracking RMS errors at most this many times the offline twin's."""
    statistics: bool = True
    """Keep the per-cycle timing statistics (off only to measure their cost)."""
    spin_us: float = 300.0
    """Busy-wait margin before each real-time tick, wall µs (the ceiling if adaptive)."""
    adaptive_spin: bool = False
    """Let the spin margin follow the observed oversleep (:class:`hil.timing.pacer.Pacer`)."""
    rt_priority: int = 0
    """Real time: SCHED_FIFO/RR priority of both node loops (1-99; 0 = normal scheduling).
    Applied where permitted, reported in ``timing.json`` ``rt`` where not."""
    rt_policy: str = "fifo"
    """``"fifo"`` or ``"rr"``, with ``rt_priority`` > 0."""
    lock_memory: bool = False
    """Real time: ``mlockall`` in both node processes."""
    plant_cpus: tuple[int, ...] = ()
    """Real time: CPU affinity of the plant process (empty = unchanged)."""
    firmware_cpus: tuple[int, ...] = ()
    """Real time: CPU affinity of the firmware process (empty = unchanged)."""
    cpu_placement: str = "none"
    """Real time: ``"auto"`` puts the plant alone on the last CPU of the process's affinity
    and the firmware on the others when there are 2 or more (``plant_cpus`` /
    ``firmware_cpus`` given win); ``"none"`` leaves the scheduler to place them."""


DEFAULT_MAX_INVALID_MEASUREMENTS = 10
"""Default ``[link] max_invalid_measurements``: 10 control periods (0.25 ms at 25 µs)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class LinkConfig:
    """E2E receiving of every node (``[link]``; see ``hil.link.sequence``).

    ============================  =====  ==============================================
    ``e2e_max_delta_counter``     1      largest counter jump taken as loss (1..7); the
                                         largest gap the firmware's time base bridges
    ``e2e_min_ok_to_valid``       1      frames in a row of a new counter sequence
                                         before the receiver adopts it (>= 1)
    ``max_invalid_measurements``  1      consecutive invalid measurement frames after
                                         which the firmware requests the safe state
                                         (``enable = 0``) and stops commanding (>= 1)
    ``resync_silence_periods``    1      control periods of the receiver's own clock a
                                         stream must have been silent (nothing taken)
                                         before a new counter sequence is adopted; while
                                         it is live, old or forged frames never are
                                         (1..100000, default 10)
    ============================  =====  ==============================================
    """

    e2e_max_delta_counter: int = DEFAULT_MAX_DELTA
    e2e_min_ok_to_valid: int = DEFAULT_MIN_OK
    max_invalid_measurements: int = DEFAULT_MAX_INVALID_MEASUREMENTS
    resync_silence_periods: int = DEFAULT_RESYNC_SILENCE


PER_RUN = "per_run"
"""``[bus] e2e_key`` / ``--e2e-key`` value: a key drawn per ``hil bench`` run (default)."""


def e2e_key_of(settings: BusSettings) -> int:
    """The E2E key a process started alone uses: the one given, else 0 ("per_run" has no
    run to draw it for: a standalone node cannot share a random key with its peer)."""
    return 0 if settings.e2e_key is None else settings.e2e_key


@dataclass(frozen=True, slots=True, kw_only=True)
class BusSettings:
    """Where the bench's CAN traffic goes (python-can names and options)."""

    interface: str = "auto"
    channel: str | None = None
    bitrate: int | None = 1_000_000
    fd: bool = False
    data_bitrate: int | None = None
    node_id: int = 1
    e2e_key: int | None = None
    """16-bit E2E key folded into every DataID (:mod:`hil.link.e2e`); None is "per_run":
    ``hil bench`` draws one per run, a node or tool started alone uses 0 (the DBC as
    written). See :func:`e2e_key_of`."""
    use_python_can_config: bool = False
    timing: tuple[tuple[str, int], ...] = ()
    """python-can bit timing (``f_clock``, ``brp``, ``tseg1``, ... or ``nom_*``/``data_*``)."""
    kwargs: tuple[tuple[str, str | int | float | bool], ...] = ()
    """Further keyword arguments of the interface's bus class (``--bus-kwargs``)."""
    given: tuple[str, ...] = ()
    """The keys the config file set (the rest are defaults python-can's config may fill)."""
