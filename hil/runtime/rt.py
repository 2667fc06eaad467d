"""Real-time hygiene for the node loops, as real-time Linux test tools apply it.

What cyclictest does before it measures, applied to the plant's and the firmware's
real-time loops, each step opt-in or harmless, and each *reported* rather than fatal when
the process may not do it (a non-root user's run never fails because of it):

=================  ====================================================================
step               what it does
=================  ====================================================================
``priority``       ``SCHED_FIFO`` (or ``SCHED_RR``) at that priority (1-99); 0 = leave
                   the scheduler alone (the default). Needs root or ``CAP_SYS_NICE``.
``cpus``           CPU affinity (``os.sched_setaffinity``); empty = leave it.
``lock_memory``    ``mlockall(MCL_CURRENT | MCL_FUTURE)``: no page fault in the loop.
``timer_slack``    ``prctl(PR_SET_TIMERSLACK, 1 ns)``: the kernel's default 50 µs slack
                   would make every sleep of a normal-priority process wake up to 50 µs
                   late. Always applied (harmless, permitted to everyone).
``gc``             the garbage collector's generations frozen and automatic collection
                   disabled inside the loop (``gc.freeze`` / ``gc.disable``), restored
                   after it: no collection pause in the middle of a tick.
``switch``         the interpreter's thread switch interval (``sys.setswitchinterval``)
                   from CPython's 5 ms to 200 µs: a node's writer thread that holds the
                   GIL when a frame arrives delays the loop's pick-up by up to that
                   interval. Always applied (harmless: it matters only while two
                   threads want the GIL, i.e. during a flush).
=================  ====================================================================

Examples
--------
>>> settings = RtSettings()
>>> report = apply_rt(settings)
>>> report.applied["timer_slack_ns"]
1
>>> with gc_paused():
...     pass
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import enum
import gc
import json
import logging
import os
import sys
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Collection, Iterator, Mapping
    from pathlib import Path

    from hil.config import TimingConfig

logger = logging.getLogger(__name__)

_PR_SET_TIMERSLACK = 29
_MCL_CURRENT = 1
_MCL_FUTURE = 2


SWITCH_INTERVAL_S = 2e-4
"""The node loops' thread switch interval (CPython's default: 5 ms). The nodes write their
tables on a thread of their own (:class:`~hil.store.records.BackgroundWriter`); when a
frame arrives while that thread holds the GIL, the loop waits until the holder drops it,
at the latest after this interval."""


class RtPolicy(enum.Enum):
    """Real-time scheduling policy for :attr:`RtSettings.priority` > 0."""

    FIFO = "fifo"
    RR = "rr"


@dataclass(frozen=True, slots=True, kw_only=True)
class RtSettings:
    """What a real-time node loop asks of the OS.

    =====================  =========  ===================================================
    field                  unit       meaning
    =====================  =========  ===================================================
    ``priority``           1..99      real-time priority; 0 = normal scheduling (default)
    ``policy``             -          :class:`RtPolicy` used when ``priority`` > 0
    ``cpus``               CPU ids    affinity; empty = unchanged
    ``lock_memory``        -          ``mlockall`` current and future pages
    ``gc_freeze``          -          freeze + disable the garbage collector in the loop
    ``switch_interval_s``  s          the interpreter's thread switch interval
    =====================  =========  ===================================================
    """

    priority: int = 0
    policy: RtPolicy = RtPolicy.FIFO
    cpus: tuple[int, ...] = ()
    lock_memory: bool = False
    gc_freeze: bool = True
    switch_interval_s: float = SWITCH_INTERVAL_S

    def __post_init__(self) -> None:
        if not 0 <= self.priority <= 99:
            raise ValueError(f"priority must be 0..99, got {self.priority}")
        if any(c < 0 for c in self.cpus):
            raise ValueError(f"cpus must be CPU ids >= 0, got {self.cpus}")
        if not 0.0 < self.switch_interval_s <= 1.0:
            raise ValueError(f"switch_interval_s must be in (0, 1] s, got "
                             f"{self.switch_interval_s}")


@dataclass(frozen=True, slots=True, kw_only=True)
class RtReport:
    """What :func:`apply_rt` did: ``applied`` settings and ``refused`` ones with why."""

    applied: dict[str, object] = field(default_factory=dict)
    refused: dict[str, str] = field(default_factory=dict)

    def as_dict(self) -> dict[str, object]:
        """JSON-ready form (for ``timing.json``)."""
        return {"applied": dict(self.applied), "refused": dict(self.refused)}


def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name, use_errno=True)
    except OSError:
        return None


def apply_rt(settings: RtSettings) -> RtReport:
    """Apply ``settings`` to the calling process; never raises for lack of permission.

    Returns
    -------
    RtReport
        Each step applied (with its value) or refused (with the OS's reason).
    """
    applied: dict[str, object] = {}
    refused: dict[str, str] = {}
    libc = _libc()
    if libc is not None and libc.prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0) == 0:
        applied["timer_slack_ns"] = 1
    else:
        refused["timer_slack_ns"] = "prctl(PR_SET_TIMERSLACK) not available"
    if settings.cpus:
        try:
            os.sched_setaffinity(0, set(settings.cpus))
            applied["cpus"] = sorted(os.sched_getaffinity(0))
        except OSError as exc:
            refused["cpus"] = exc.strerror or str(exc)
    if settings.priority > 0:
        policy = os.SCHED_FIFO if settings.policy is RtPolicy.FIFO else os.SCHED_RR
        try:
            os.sched_setscheduler(0, policy, os.sched_param(settings.priority))
            applied["priority"] = settings.priority
            applied["policy"] = settings.policy.value
        except PermissionError:
            refused["priority"] = (f"SCHED_{settings.policy.name} {settings.priority} not "
                                   "permitted (needs root or CAP_SYS_NICE); running at "
                                   "normal priority")
        except OSError as exc:
            refused["priority"] = exc.strerror or str(exc)
    if settings.lock_memory:
        if libc is not None and libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
            applied["lock_memory"] = True
        else:
            err = ctypes.get_errno()
            refused["lock_memory"] = (os.strerror(err) if err else "mlockall not available")
    applied["gc_freeze"] = settings.gc_freeze
    sys.setswitchinterval(settings.switch_interval_s)
    applied["switch_interval_s"] = sys.getswitchinterval()
    report = RtReport(applied=applied, refused=refused)
    for key, why in refused.items():
        logger.warning("real-time hygiene: %s refused: %s", key, why)
    return report


def normal_priority() -> None:
    """Put the calling thread back to ``SCHED_OTHER`` if it inherited a real-time policy.

    A node's :class:`~hil.store.records.BackgroundWriter` runs this first: the loop's
    ``SCHED_FIFO`` is inherited by the threads it starts, and at equal FIFO priority on
    the loop's CPU the writer would run each job to its end before the loop could take
    the next frame; at normal priority the loop preempts it when a frame arrives. Linux
    applies ``sched_setscheduler(0, ...)`` to the calling thread only, and lowering one's
    own priority is always permitted.
    """
    realtime = {getattr(os, n) for n in ("SCHED_FIFO", "SCHED_RR") if hasattr(os, n)}
    with contextlib.suppress(OSError, AttributeError):
        if os.sched_getscheduler(0) in realtime:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


class GcPause:
    """Freeze the collector's generations and disable collection between start and stop.

    The objects alive at :meth:`start` move to the permanent generation (never
    scanned), so the loop allocates into young generations that are collected once,
    after :meth:`stop`. Both calls are idempotent; ``enabled=False`` makes them no-ops.
    """

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled
        self._active = False
        self._was_enabled = False

    def start(self) -> None:
        """Collect once, freeze, disable."""
        if not self.enabled or self._active:
            return
        self._was_enabled = gc.isenabled()
        gc.collect()
        gc.freeze()
        gc.disable()
        self._active = True

    def stop(self) -> None:
        """Unfreeze and restore the collector as it was."""
        if not self._active:
            return
        gc.unfreeze()
        if self._was_enabled:
            gc.enable()
        self._active = False


@contextlib.contextmanager
def gc_paused(enabled: bool = True) -> Iterator[None]:
    """:class:`GcPause` as a context manager."""
    pause = GcPause(enabled)
    pause.start()
    try:
        yield
    finally:
        pause.stop()


def placement(role: str, cpus: Collection[int]) -> tuple[int, ...]:
    """``[timing] cpu_placement = "auto"``: the CPUs of the ``"plant"`` or ``"firmware"``
    node among ``cpus`` (the process's affinity): the plant alone on the last one, the
    firmware on the others; ``()`` (leave it) with fewer than 2.

    The plant's pick-up of a command is the tail of a short period (issue 30: p99 260 µs
    of a 700 µs period over udp_multicast): on a CPU of its own the plant is never
    waiting for the firmware (or the bench's monitor) to leave the CPU when the command
    arrives. Both nodes inherit one mask from ``hil bench``, so they agree.

    >>> placement("plant", {0, 1}), placement("firmware", {0, 1})
    ((1,), (0,))
    >>> placement("firmware", {0, 1, 2, 3}), placement("plant", {3})
    ((0, 1, 2), ())
    """
    ordered = sorted(cpus)
    if len(ordered) < 2:
        return ()
    return (ordered[-1],) if role == "plant" else tuple(ordered[:-1])


def node_settings(timing: TimingConfig, role: str) -> RtSettings:
    """The :class:`RtSettings` of the ``"plant"`` or ``"firmware"`` node from ``[timing]``
    (``plant_cpus`` / ``firmware_cpus`` given win over ``cpu_placement = "auto"``)."""
    cpus = timing.plant_cpus if role == "plant" else timing.firmware_cpus
    if not cpus and timing.cpu_placement == "auto":
        cpus = placement(role, os.sched_getaffinity(0))
    return RtSettings(priority=timing.rt_priority, policy=RtPolicy(timing.rt_policy),
                      cpus=cpus, lock_memory=timing.lock_memory)


def bench_cpus(timing: TimingConfig) -> tuple[int, ...]:
    """The CPUs the bench's own processes keep to under ``cpu_placement = "auto"``: the
    firmware's, so the plant's CPU stays the plant's alone (``()``: leave them).

    The bench's monitor and the embedded hub relay every frame; on the plant's CPU they
    would wait behind the plant's real-time loop until the scheduler moved them.
    """
    if timing.cpu_placement != "auto" or timing.plant_cpus or timing.firmware_cpus:
        return ()
    return placement("firmware", os.sched_getaffinity(0))


def pin_process(pid: int, cpus: Collection[int]) -> bool:
    """Set the affinity of every thread of process ``pid`` (threads it starts later inherit
    it); False when the process or the permission is not there."""
    done = False
    for _ in range(2):  # a thread started while the first pass ran
        try:
            tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
        except OSError:
            return False
        for tid in tids:
            with contextlib.suppress(OSError):
                os.sched_setaffinity(tid, set(cpus))
                done = True
    return done


def refusal_lines(reports: Mapping[str, object]) -> list[str]:
    """One line per refused step of :func:`read_reports`' reports, the nodes that share a
    reason named together (a priority refused to both nodes is said once).

    >>> why = "SCHED_FIFO 80 not permitted"
    >>> refusal_lines({"plant": {"refused": {"priority": why}},
    ...                "firmware": {"refused": {"priority": why}}})
    ['real-time hygiene: priority refused to plant and firmware: SCHED_FIFO 80 not permitted']
    """
    by_reason: dict[tuple[str, str], list[str]] = {}
    for role, report in reports.items():
        refused = report.get("refused", {}) if isinstance(report, dict) else {}
        for key, why in (refused.items() if isinstance(refused, dict) else ()):
            by_reason.setdefault((str(key), str(why)), []).append(role)
    return [f"real-time hygiene: {key} refused to {' and '.join(roles)}: {why}"
            for (key, why), roles in by_reason.items()]


def write_report(out: Path, role: str, report: RtReport) -> None:
    """``OUT/rt_<role>.json``: what the node's real-time hygiene did (read by ``hil bench``)."""
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / f".rt_{role}.json.tmp"
    tmp.write_text(json.dumps(report.as_dict(), indent=2), encoding="utf-8")
    tmp.replace(out / f"rt_{role}.json")


def read_reports(out: Path) -> dict[str, object]:
    """The nodes' reports found in ``out`` and the bench's own placement (``rt_bench.json``,
    under ``cpu_placement = "auto"``); ``{}`` when none ran in real time."""
    found: dict[str, object] = {}
    for role in ("plant", "firmware", "bench"):
        path = out / f"rt_{role}.json"
        if path.is_file():
            try:
                found[role] = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                logger.warning("unreadable %s", path)
    return found
