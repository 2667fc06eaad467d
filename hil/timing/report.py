"""``timing.json`` of a bench run (docs/design/spec.md §5) and its pass/fail checks."""

from __future__ import annotations

from dataclasses import asdict
from typing import TYPE_CHECKING, Any

from hil.config import BenchMode
from hil.ending import EndReason
from hil.faults.report import accounting
from hil.timing.stats import (
    differences,
    extent,
    histogram_blocks,
    in_memory,
    mapped,
    summary_blocks,
    summary_us,
)

if TYPE_CHECKING:
    from collections.abc import Callable

    from hil.config import BenchConfig
    from hil.store.records import FirmwareRecord, LinkCounters, PlantTiming
    from hil.timing.stats import Blocks


def _thresholds(config: BenchConfig) -> dict[str, Any]:
    t = config.timing
    return {
        "max_latency_p99_us": t.max_latency_p99_us,
        "max_latency_p99_period_ratio": t.max_latency_p99_period_ratio,
        "max_period_error_p99_us": t.max_period_error_p99_us,
        "max_deadline_miss_ratio": t.max_deadline_miss_ratio,
        "max_frames_lost": t.max_frames_lost,
        "max_frames_corrupt": t.max_frames_corrupt,
        "max_tracking_ratio": t.max_tracking_ratio,
    }


def timing_report(
    config: BenchConfig,
    mode: BenchMode,
    plant: PlantTiming,
    firmware: FirmwareRecord,
    firmware_link: LinkCounters,
    *,
    frames_per_id: dict[str, int] | None = None,
    wall_s: float | None = None,
    extra_violations: list[str] | None = None,
    columns: Callable[[str], Blocks] | None = None,
    injected: dict[str, int] | None = None,
) -> dict[str, Any]:
    """Statistics of both nodes, the thresholds and the verdict.

    ``columns(name)``, when given, is one sample column (``tick``, ``late_us``,
    ``busy_us``, ``latency_us`` of the plant, ``step_ns`` of the firmware) as a block
    source (:data:`hil.timing.stats.Blocks`), read instead of the lists of ``plant``
    and ``firmware``: the report holds a few blocks at a time, never a column (streamed
    runs, memory flat in the run length).

    ``injected`` are the frame counters the fault schedule alone causes (lost, duplicate,
    out_of_order, corrupt); the report splits each total into ``injected`` and
    ``unexplained`` and the thresholds apply to the unexplained ones.
    """
    realtime = mode is BenchMode.REALTIME

    def load(name: str) -> Blocks:
        if columns is not None:
            return columns(name)
        source = firmware if name == "step_ns" else plant
        return in_memory(getattr(source, name))

    # each statistic reads its column block by block (memory flat in the run length)
    cycles = plant.cycles or extent(load("tick"))[0]
    wall_period_us = config.control_period * config.timing.time_scale * 1e6
    period_us = summary_blocks(mapped(differences(load("tick")), lambda d: d * 1e6))
    latency = load("latency_us")
    latency_extent = extent(latency)  # one pass for both
    latency_us = summary_blocks(latency, known=latency_extent)
    histogram = histogram_blocks(latency, known=latency_extent)
    # -1: a period without a measurement (lost)
    compute_us = summary_blocks(mapped(load("step_ns"), lambda ns: ns[ns >= 0] / 1e3))
    period_error_us = summary_blocks(load("late_us")) if realtime else summary_us([])
    busy_us = summary_blocks(load("busy_us"))
    plant_link = plant.link
    lost = plant_link.lost + firmware_link.lost
    corrupt = plant_link.corrupt + firmware_link.corrupt
    misses = plant.deadline_misses if realtime else 0
    report: dict[str, Any] = {
        "mode": mode.value,
        "cycles": cycles,
        "time_scale": config.timing.time_scale if realtime else None,
        "nominal_period_us": wall_period_us if realtime else None,
        "period_us": period_us,
        "period_error_us": period_error_us,
        "latency_us": latency_us,
        "compute_us": compute_us,
        "histogram_us": histogram,
        "loop_busy_us": busy_us,
        "loop_cpu_per_cycle_us": plant.loop_cpu_s / cycles * 1e6 if cycles else None,
        "deadline_misses": misses,
        "stale_commands": plant.stale_commands,
        "frames_lost": lost,
        "frames_duplicate": plant_link.duplicate + firmware_link.duplicate,
        "frames_out_of_order": plant_link.out_of_order + firmware_link.out_of_order,
        "frames_corrupt": corrupt,
        "frames_unknown_id": plant_link.unknown_id + firmware_link.unknown_id,
        "frames_error": plant_link.error_frames + firmware_link.error_frames,
        "link": {"plant_rx": asdict(plant_link), "firmware_rx": asdict(firmware_link)},
        "watchdog_tripped_at_cycle": plant.watchdog_tick if plant.watchdog_tick >= 0 else None,
        "frame_rate_hz": ({name: count / wall_s for name, count in frames_per_id.items()}
                          if frames_per_id and wall_s else {}),
        "thresholds": _thresholds(config),
    }
    counted = {"lost": report["frames_lost"], "duplicate": report["frames_duplicate"],
               "out_of_order": report["frames_out_of_order"], "corrupt": corrupt}
    report.update(accounting(counted, injected or {}))
    violations = check(report, config, realtime=realtime)
    violations += extra_violations or []
    report["passed"] = not violations
    report["violations"] = violations
    return report


UNFINISHED = frozenset({EndReason.SIGINT, EndReason.SIGTERM, EndReason.SIGHUP,
                        EndReason.PEER_LOST, EndReason.TRANSPORT_ERROR, EndReason.DISK_FULL,
                        EndReason.QUIT, EndReason.KILLED})
"""Endings of a run that did not complete its steps (``completed`` false)."""
_PLANNED_ENDS = frozenset({EndReason.WATCHDOG, EndReason.FAULT_LATCH})
"""Endings that stop a run early on purpose (the safe state held, then the end)."""


def mark_completion(report: dict[str, Any], ended_by: EndReason, steps: int,
                    planned: int) -> None:
    """Set ``ended_by``, ``completed`` and, on an incomplete run, ``passed`` false.

    A run completed when it ran every planned step, or stopped early by a latch of its
    own safety reaction (watchdog, fault latch: the run ends ``safe_hold_s`` later by
    design). Any other ending (a signal, a lost peer, the bus, a full disk, a kill)
    leaves it incomplete, and an incomplete run never passed.

    Examples
    --------
    >>> r = {"passed": True, "violations": []}
    >>> mark_completion(r, EndReason.SIGINT, 10, 100)
    >>> r["completed"], r["passed"], r["violations"]
    (False, False, ['run not completed: sigint after 10 of 100 steps'])
    """
    report["ended_by"] = ended_by.value
    completed = ended_by not in UNFINISHED and (steps >= planned or ended_by in _PLANNED_ENDS)
    report["completed"] = completed
    if not completed:
        report["passed"] = False
        report.setdefault("violations", []).append(
            f"run not completed: {ended_by.value} after {steps} of {planned} steps")


def check(report: dict[str, Any], config: BenchConfig, *, realtime: bool) -> list[str]:
    """The thresholds a report violates, one readable line each."""
    t = config.timing
    out: list[str] = []
    unexplained = report.get("unexplained") or {"lost": report["frames_lost"],
                                                "corrupt": report["frames_corrupt"]}
    what = " (unexplained: not injected by the fault schedule)" if report.get(
        "injected") and any(report["injected"].values()) else ""
    if unexplained["lost"] > t.max_frames_lost:
        out.append(f"frames lost: {unexplained['lost']} > {t.max_frames_lost}{what}")
    if unexplained["corrupt"] > t.max_frames_corrupt:
        out.append(f"frames corrupt: {unexplained['corrupt']} > {t.max_frames_corrupt}{what}")
    # a repeated or out-of-order frame no fault schedule explains is another sender's (a
    # replay, a forger): the receivers dropped it, and the run says it was there
    foreign = unexplained.get("duplicate", 0) + unexplained.get("out_of_order", 0)
    if foreign:
        out.append(f"frames out of sequence: {foreign} repeated or out-of-order frames no "
                   "fault schedule sent (another sender on the bus: see link.*_rx)")
    if report["watchdog_tripped_at_cycle"] is not None:
        out.append(f"plant watchdog tripped at cycle {report['watchdog_tripped_at_cycle']} "
                   f"(no command for {t.watchdog_ticks} ticks)")
    if not realtime:
        return out
    cycles = max(report["cycles"], 1)
    ratio = report["deadline_misses"] / cycles
    if ratio > t.max_deadline_miss_ratio:
        out.append(f"deadline misses: {report['deadline_misses']} of {report['cycles']} "
                   f"cycles = {ratio:.3%} > {t.max_deadline_miss_ratio:.3%}")
    p99 = report["latency_us"]["p99"]
    if p99 is not None and t.max_latency_p99_us is not None and p99 > t.max_latency_p99_us:
        out.append(f"latency p99 {p99:.0f} µs > {t.max_latency_p99_us:.0f} µs")
    if p99 is not None and t.max_latency_p99_period_ratio is not None:
        limit = t.max_latency_p99_period_ratio * report["nominal_period_us"]
        if p99 > limit:
            out.append(f"latency p99 {p99:.0f} µs > {t.max_latency_p99_period_ratio:g} x "
                       f"wall period = {limit:.0f} µs")
    pe = report["period_error_us"]["p99"]
    if pe is not None and t.max_period_error_p99_us is not None and pe > t.max_period_error_p99_us:
        out.append(f"period error p99 {pe:.0f} µs > {t.max_period_error_p99_us:.0f} µs")
    return out


def tracking_violations(bench: dict[str, Any], twin: dict[str, Any], ratio: float) -> list[str]:
    """Tracking RMS errors of a real-time run more than ``ratio`` x its offline twin's."""
    out = []
    for key in ("position_error_rms_rad", "speed_error_rms_rad_s"):
        if bench[key] > ratio * twin[key]:
            out.append(f"{key} {bench[key]:.3g} > {ratio:g} x offline twin {twin[key]:.3g}")
    return out
