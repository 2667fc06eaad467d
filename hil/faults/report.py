"""The ``faults`` section of metrics.json and timing.json: each scheduled fault, when it was
injected, when and by what it was detected (or ``"not detected"``), the reaction and the
time to the safe state against its stated bound.

Inputs are what the nodes wrote (``plant_faults.json``, ``firmware_faults.json``: per-entry
injection records and the anomalies each receiver saw, with simulated times) and the
plant's latch (watchdog tick or a safety latch). Offline, the twin's edges provide the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from hil.faults.schedule import (
    COMMAND_TARGET,
    KINDS,
    MEASUREMENT_TARGET,
    FaultClass,
    FaultEntry,
    FaultKind,
    FaultSchedule,
)

if TYPE_CHECKING:
    from collections.abc import Iterable, Mapping

NOT_DETECTED = "not detected"

DETECT_SLACK_PERIODS = 3
"""A loss is seen at the next frame; a reordered frame one frame later; 3 periods cover
both plus the firmware's one-period offset in time stamps."""

_COMMAND_NAMES = ("GateCommand", "PwmCommand")
_PLANT_SENDS = ("Measurement", "PlantHeartbeat", "PlantTruthPosition", "PlantTruthCurrent",
                "BenchControl")


@dataclass(frozen=True, slots=True, kw_only=True)
class Latch:
    """The plant's safe-state latch of a run (if any): when and why."""

    t_s: float
    cause: str
    """e.g. "watchdog", "over-current trip", "disable request"."""
    bound_s: float
    """The stated bound of that reaction (time from fault to safe state), s."""
    deadline_s: float | None = None
    """A trip's bound as a time: the true state's crossing of its limit plus the trip's
    reaction time (:mod:`hil.faults.latch`); each fault's bound is then ``deadline_s``
    minus its injection. ``-inf``: the true states never crossed (the bound is missed)."""


def _messages(target: str) -> tuple[str, ...]:
    if target == MEASUREMENT_TARGET:
        return ("Measurement",)
    if target == COMMAND_TARGET:
        return _COMMAND_NAMES
    return (target,)


def _receiver(messages: tuple[str, ...]) -> str:
    return "firmware" if messages[0] in _PLANT_SENDS else "plant"


_MISSED = {"hold": "holds the last command", "zero": "applies zero voltage (missed_command "
           "= zero)", "safe": "applies the safe state for that period (missed_command = safe)"}


def link_reaction(entry: FaultEntry, missed_command: str = "hold") -> str:
    """What the drive (or the plant) does about a link fault on ``entry``'s target."""
    target = entry.target
    missed = _MISSED.get(missed_command, missed_command)
    if entry.kind is FaultKind.DELAY:
        if target == MEASUREMENT_TARGET:
            return ("none by E2E (counters stay consecutive): the firmware acts on old "
                    "measurements")
        return "none by E2E: the plant applies late commands (the newest it holds)"
    if target == MEASUREMENT_TARGET:
        return ("firmware drops the frame (E2E), keeps time by the counter gap; the plant "
                f"{missed}")
    if target == COMMAND_TARGET:
        return f"plant drops the frame (E2E) and {missed}"
    return "receiver drops or ignores the frame"


def _node_entry(nodes: Mapping[str, Any], node: str, index: int) -> dict[str, Any] | None:
    for rec in nodes.get(node, {}).get("entries", []):
        if rec.get("index") == index:
            return dict(rec)
    return None


def fault_section(
    schedule: FaultSchedule,
    nodes: Mapping[str, Any],
    *,
    run_end_s: float,
    latch: Latch | None = None,
    physical: Mapping[int, Mapping[str, Any]] | None = None,
    period_s: float = 25e-6,
    latency_s: float = 0.0,
    missed_command: str = "hold",
) -> list[dict[str, Any]]:
    """One report object per scheduled fault.

    Parameters
    ----------
    schedule : FaultSchedule
        The run's schedule.
    nodes : mapping
        ``{"plant": ..., "firmware": ...}`` as the nodes' ``*_faults.json`` hold them.
    run_end_s : float
        Simulated time the run reached, s.
    latch : Latch, optional
        The plant's safe-state latch, if one happened.
    physical : mapping, optional
        Per schedule index, what the plant reports about a physical fault
        (``injected_at_s``, ``detected_at_s``, ``detected_by``, ``reaction``).
    period_s : float
        Control period, s. A receiver event counts as detecting a link fault from its first
        affected frame until :data:`DETECT_SLACK_PERIODS` periods after its last one (a
        loss shows when the next frame arrives).
    missed_command : str
        ``[safety] missed_command`` of the run (what the plant applies without a command).
    latency_s : float
        Real time: the link's largest latency in simulated seconds (wall latency /
        time_scale), added to that window (the next frame arrives that much later).
    """
    detect_slack_s = DETECT_SLACK_PERIODS * period_s + latency_s
    out: list[dict[str, Any]] = []
    for index, entry in enumerate(schedule.entries):
        item = entry.as_dict()
        item["index"] = index
        item["class"] = entry.kind.fault_class.value
        item["modes"] = [m.value for m in KINDS[entry.kind].modes]
        injected_at: float | None = None
        detected_at: float | None = None
        detected_by = NOT_DETECTED
        reaction = "none"
        if entry.kind.fault_class is FaultClass.LINK:
            messages = _messages(entry.target)
            sender = "plant" if _receiver(messages) == "firmware" else "firmware"
            if entry.kind is FaultKind.SILENCE:
                sender = "plant" if entry.target == MEASUREMENT_TARGET else "firmware"
                messages = ("Measurement",) if sender == "plant" else _COMMAND_NAMES
            rec = _node_entry(nodes, sender, index) or _node_entry(nodes, "bench", index)
            last_at: float | None = None
            if rec is not None:
                injected_at = rec.get("first_injected_s")
                last_at = rec.get("last_injected_s")
                item["frames_affected"] = rec.get("frames_affected", 0)
            receiver = _receiver(messages)
            if injected_at is not None:
                until = (last_at if last_at is not None else injected_at) + detect_slack_s
                for ev in nodes.get(receiver, {}).get("detected", []):
                    if (injected_at - 1e-12 <= ev["t_s"] <= until + 1e-12
                            and ev["message"] in messages):
                        detected_at = ev["t_s"]
                        detected_by = f"{receiver} E2E receiver: {ev['message']} {ev['event']}"
                        break
            reaction = (link_reaction(entry, missed_command) if detected_at is not None
                        else "none")
            if entry.kind is FaultKind.DELAY:
                reaction = link_reaction(entry, missed_command)
        else:
            info = dict((physical or {}).get(index, {}))
            injected_at = info.get("injected_at_s",
                                   entry.start_s if entry.start_s < run_end_s else None)
            detected_at = info.get("detected_at_s")
            detected_by = info.get("detected_by", NOT_DETECTED) or NOT_DETECTED
            reaction = info.get("reaction", "none")
        item["injected_at_s"] = injected_at
        item["detected_at_s"] = detected_at
        item["detected_by"] = detected_by
        item["reaction"] = reaction
        item["safe_state_at_s"] = None
        item["time_to_safe_state_s"] = None
        item["bound_s"] = None
        item["met_bound"] = None
        if (latch is not None and injected_at is not None and injected_at <= latch.t_s
                and entry.start_s <= latch.t_s and can_cause(entry, latch)):
            item["safe_state_at_s"] = latch.t_s
            item["time_to_safe_state_s"] = latch.t_s - injected_at
            bound = latch.bound_s
            if latch.deadline_s is not None:
                bound = latch.deadline_s - injected_at
            item["bound_s"] = bound if math.isfinite(bound) else None
            item["met_bound"] = (latch.t_s - injected_at <= bound + 1e-12
                                 if math.isfinite(bound) else
                                 (False if latch.deadline_s is not None else None))
            item["reaction"] = (f"{reaction}; safe state by {latch.cause}" if reaction != "none"
                                else f"safe state by {latch.cause}")
            if detected_at is None:
                item["detected_at_s"] = latch.t_s
                item["detected_by"] = latch.cause
        out.append(item)
    return out


def can_cause(entry: FaultEntry, latch: Latch) -> bool:
    """Whether ``entry`` can explain ``latch``.

    A watchdog latch needs every command of its window withheld: a fault that takes away
    every frame of its stream (silence; drop ``every = 1`` or ``rate`` >= 0.5;
    corrupt_crc / stale_counter ``every = 1``) active from the start of that window. A trip
    (over-current, over-speed, over-voltage) can follow any physical fault active before it.
    The firmware's safe-state request follows invalid measurement frames: a link fault on
    the measurements active when the latch came.
    """
    if latch.cause.startswith("firmware safe-state request"):
        return (entry.kind.fault_class is FaultClass.LINK
                and entry.target == MEASUREMENT_TARGET and entry.kind is not FaultKind.DELAY
                and entry.start_s <= latch.t_s <= entry.end_s + 1e-12)
    if not latch.cause.startswith("plant watchdog"):
        return entry.kind.fault_class is not FaultClass.LINK and entry.start_s <= latch.t_s
    if entry.kind.fault_class is not FaultClass.LINK:
        return entry.kind is FaultKind.STALL or entry.kind is FaultKind.OPEN_PHASE
    if entry.start_s > latch.t_s or entry.end_s < latch.t_s - 1e-12:
        return False
    kind = entry.kind
    if kind is FaultKind.SILENCE:
        return True
    if kind is FaultKind.DROP:
        rate = entry.param("rate")
        return bool((rate is not None and rate >= 0.5) or entry.param("every") == 1)
    if kind in (FaultKind.CORRUPT_CRC, FaultKind.STALE_COUNTER):
        return bool(entry.param("every") == 1)
    return False


def latch_caused_by_fault(section: list[dict[str, Any]]) -> bool:
    """True when a scheduled fault was injected before the latch (fault_latch ending)."""
    return any(item["safe_state_at_s"] is not None for item in section)


def latch_met_bounds(section: list[dict[str, Any]]) -> bool:
    """True when the reaction met its bound for the fault that caused the latch.

    The fault injected last before the latch is taken as its cause (the earlier ones were
    survived).
    """
    causing = [i for i in section if i["safe_state_at_s"] is not None]
    if not causing:
        return True
    last = max(causing, key=lambda i: i["injected_at_s"])
    return last["met_bound"] is not False  # None: a trip with no bound of its own


def accounting(counted: Mapping[str, int], injected: Mapping[str, int]) -> dict[str, Any]:
    """``injected`` and ``unexplained`` frame counters of timing.json."""
    keys = ("lost", "duplicate", "out_of_order", "corrupt")
    inj = {k: int(injected.get(k, 0)) for k in keys}
    return {
        "injected": inj,
        "unexplained": {k: max(0, int(counted.get(k, 0)) - inj[k]) for k in keys},
    }


def sum_injected(*parts: Mapping[str, Any]) -> dict[str, int]:
    """Sum of the nodes' ``injected`` counters."""
    total = dict.fromkeys(("lost", "duplicate", "out_of_order", "corrupt"), 0)
    for part in parts:
        for key, value in part.get("injected", {}).items():
            total[key] = total.get(key, 0) + int(value)
    return total


_NO_MISS_KINDS = frozenset({FaultKind.DUPLICATE, FaultKind.BABBLE})
"""Link kinds that never take an answer away: a duplicate is dropped by the receiver, a
babble flood is a third node's frames (their cost shows as latency, not as a lost answer)."""


def scheduled_miss_ticks(schedule: FaultSchedule, nodes: Mapping[str, Any]) -> set[int]:
    """The real-time ticks whose deadline miss the schedule caused.

    A miss at tick k means no command answering measurement k - 1 had arrived; it is the
    schedule's when that measurement or its command was dropped, corrupted, given a stale
    counter, replayed, reordered or held back (``delay``: ``periods`` ticks more) by a link
    fault on the measurement or the command (the senders' records, ``plant_faults.json`` and
    ``firmware_faults.json``, list the steps they faulted; the firmware's step j answers
    measurement j). Each record keeps the steps of the first
    :data:`hil.link.faults.STEPS_KEPT` frames: a miss beyond those stays unexplained.
    """
    ticks: set[int] = set()
    entries = schedule.entries
    for node in ("plant", "firmware"):
        for rec in nodes.get(node, {}).get("entries", []):
            index = rec.get("index")
            if not isinstance(index, int) or not 0 <= index < len(entries):
                continue
            entry = entries[index]
            if (entry.kind.fault_class is not FaultClass.LINK or entry.kind in _NO_MISS_KINDS
                    or not _answers_path(entry.target)):
                continue
            extra = (int(entry.param("periods")) if entry.kind is FaultKind.DELAY
                     else 1 if entry.kind in (FaultKind.REORDER, FaultKind.REPLAY) else 0)
            for step in _ints(rec.get("steps", [])):
                ticks.update(range(step + 1, step + 2 + extra))
    return ticks


def _answers_path(target: str) -> bool:
    return target in (MEASUREMENT_TARGET, COMMAND_TARGET, "Measurement", *_COMMAND_NAMES)


def _ints(values: Iterable[Any]) -> Iterable[int]:
    return (int(v) for v in values if isinstance(v, int | float))
