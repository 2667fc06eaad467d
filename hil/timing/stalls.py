"""Host stalls: when the machine took a CPU away from everything running on it.

On a virtual machine the hypervisor may deschedule a virtual CPU for milliseconds (steal
time); nothing inside the guest, however high its priority, runs then. A **watcher** per
CPU, pinned to it at the top ``SCHED_FIFO`` priority (which preempts every process of the
bench), wakes every ``period_s`` and records each wake-up later than ``threshold_s`` as
a stall ``(due, woke)`` on the monotonic clock the bench's nodes time their ticks with
(:func:`time.perf_counter`). A deadline miss whose answer window lost most of its time
to stalls is the machine's, not the bench's (:func:`explain_misses`).

    python -m hil.timing.stalls --cpu 0 --out stalls-0.txt     # until SIGTERM / SIGINT
    python -m hil.timing.stalls --cpu 1 --out s.txt --duration 10   # this host, 10 s

At the end it prints one line: the stalls, the time they took and the longest.

Without the privilege for ``SCHED_FIFO`` the watcher says so and exits 2: at normal
priority its lateness would include the bench's own load and explain nothing.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from collections.abc import Collection, Iterable, Sequence

WATCH_PERIOD_S = 1e-3
"""How often a watcher wakes."""
STALL_THRESHOLD_S = 2e-3
"""A wake-up this late is a stall (a FIFO-99 thread on an idle guest CPU wakes within
~0.1 ms; a stall is an order of magnitude beyond that)."""


@dataclass(frozen=True, slots=True)
class Stall:
    """A time no guest thread ran on ``cpu`` (s on the monotonic clock)."""

    cpu: int
    due_s: float
    woke_s: float

    @property
    def length_s(self) -> float:
        """How long the stall was (s)."""
        return self.woke_s - self.due_s


def merged(stalls: Iterable[Stall]) -> list[tuple[float, float]]:
    """The union of the stalls of all CPUs as sorted, disjoint ``(start, end)`` spans (s):
    the time at least one CPU was gone."""
    spans = sorted((s.due_s, s.woke_s) for s in stalls)
    out: list[tuple[float, float]] = []
    for start, end in spans:
        if out and start <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], end))
        else:
            out.append((start, end))
    return out


def stolen_s(spans: Sequence[tuple[float, float]], start: float, end: float) -> float:
    """The time of ``spans`` (from :func:`merged`) within ``[start, end]`` (s)."""
    return sum(max(0.0, min(e, end) - max(s, start)) for s, e in spans)


@dataclass(frozen=True, slots=True)
class MissExplanation:
    """The deadline misses of a run split into the machine's, the fault schedule's and the
    bench's."""

    by_host: list[int]
    """Ticks whose answer had less than a median round trip of time the host left it."""
    unexplained: list[int]
    slack_s: float
    """The wall period less the median round trip (s): what a tick may lose to stalls and
    still be answered in time."""
    by_schedule: list[int] = field(default_factory=list)
    """Ticks whose measurement or command a scheduled link fault took away."""


class Indexed(Protocol):
    """A column read by index (a list, an array, or a table on disk)."""

    def __len__(self) -> int: ...

    def __getitem__(self, index: int, /) -> float: ...


def with_aftermath(spans: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    """``spans`` each followed by as long again (merged): the backlog a stall leaves (the
    plant's catch-up ticks, the frames queued in the hub and the nodes) takes up to as long
    as the stall to clear, since every process that clears it was held up with it.

    >>> with_aftermath([(1.0, 1.1), (1.15, 1.2)])
    [(1.0, 1.25)]
    """
    return merged(Stall(0, start, end + (end - start)) for start, end in spans)


def explain_misses(miss_ticks: Sequence[int], tick_s: Indexed,
                   late_s: Indexed, spans: Sequence[tuple[float, float]], *,
                   wall_period_s: float, latency_p50_s: float,
                   scheduled: Collection[int] = ()) -> MissExplanation:
    """Which deadline misses the host stalls (or the fault schedule) explain.

    A miss at tick k means the command answering measurement k-1 (sent at tick k-1) had
    not arrived when tick k started. The time the host left that answer is the window
    ``tick_s[k] - tick_s[k-1]`` less what stalls took of it; a round trip normally needs
    ``latency_p50_s``, so with less left the miss is the host's, provided the window was
    not cut short by a late tick k-1 the host did not cause: after a stall the plant's
    ticks catch up back to back, and tick k-1's lateness ``late_s[k-1]`` counts as the
    host's when stalls cover all of it but the slack (wall period less the median round
    trip). What stalls take of a window includes their aftermath (:func:`with_aftermath`:
    each stall followed by as long again). When the median round trip itself exceeds the
    wall period, no miss is the host's: such a bench misses its deadlines by itself.
    A miss at a tick in ``scheduled`` (:func:`hil.faults.report.scheduled_miss_ticks`) is
    the fault schedule's, whatever the stalls.
    """
    slack = max(wall_period_s - latency_p50_s, 0.0)
    spans = with_aftermath(spans)
    by_host: list[int] = []
    unexplained: list[int] = []
    by_schedule: list[int] = []
    for k in miss_ticks:
        if k in scheduled:
            by_schedule.append(k)
            continue
        if not 0 < k < len(tick_s) or latency_p50_s >= wall_period_s:
            # a bench whose median round trip misses the period misses by itself
            unexplained.append(k)
            continue
        start, end = float(tick_s[k - 1]), float(tick_s[k])
        left = (end - start) - stolen_s(spans, start, end)
        late = max(float(late_s[k - 1]), 0.0)
        late_by_host = late - stolen_s(spans, start - late, start) <= slack
        (by_host if left < latency_p50_s and late_by_host else unexplained).append(k)
    return MissExplanation(by_host=by_host, unexplained=unexplained, slack_s=slack,
                           by_schedule=by_schedule)


def read_stalls(path: Path) -> list[Stall]:
    """The stalls a watcher wrote (``cpu due_s woke_s`` per line; a torn last line is
    ignored)."""
    out: list[Stall] = []
    for line in path.read_text(encoding="utf-8").splitlines():
        parts = line.split()
        if len(parts) == 3:
            try:
                out.append(Stall(int(parts[0]), float(parts[1]), float(parts[2])))
            except ValueError:
                continue
    return out


class StallWatchers:
    """One watcher process per CPU of this process's affinity, writing ``stalls-<cpu>.txt``
    into ``folder``; :meth:`stop` ends them and says whether every one could watch."""

    def __init__(self, folder: Path, cpus: Iterable[int] | None = None) -> None:
        self.folder = folder
        self.cpus = sorted(os.sched_getaffinity(0) if cpus is None else cpus)
        self.procs: dict[int, subprocess.Popen[str]] = {}
        self.messages: list[str] = []

    def start(self) -> None:
        """Start the watchers."""
        self.folder.mkdir(parents=True, exist_ok=True)
        for cpu in self.cpus:
            self.procs[cpu] = subprocess.Popen(
                [sys.executable, "-m", "hil.timing.stalls", "--cpu", str(cpu), "--out",
                 str(self.path(cpu))], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                text=True)

    def path(self, cpu: int) -> Path:
        """The stall file of ``cpu``."""
        return self.folder / f"stalls-{cpu}.txt"

    def stop(self) -> bool:
        """Stop the watchers (SIGTERM, then SIGKILL after 5 s); False when one could not
        watch (no SCHED_FIFO: its reason is in :attr:`messages`)."""
        ok = bool(self.procs)
        for cpu, proc in self.procs.items():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            if proc.returncode != 0:
                ok = False
                text = proc.stderr.read().strip() if proc.stderr else ""
                self.messages.append(f"stall watcher on CPU {cpu} exited {proc.returncode}: "
                                     f"{text}")
            if proc.stderr:
                proc.stderr.close()
        return ok

    def stalls(self) -> list[Stall]:
        """Every stall the watchers recorded."""
        return [st for cpu in self.cpus if self.path(cpu).exists()
                for st in read_stalls(self.path(cpu))]


def host_report(stalls: Sequence[Stall], explained: MissExplanation | None, *,
                cpus: Sequence[int], watched: bool) -> dict[str, object]:
    """The ``timing.json`` section ``host_stalls`` (units in the keys)."""
    spans = merged(stalls)
    return {
        "watched": watched,
        "cpus": list(cpus),
        "threshold_ms": STALL_THRESHOLD_S * 1e3,
        "stalls": len(stalls),
        "stolen_s": sum(e - s for s, e in spans),
        "longest_ms": max((st.length_s for st in stalls), default=0.0) * 1e3,
        "deadline_misses_by_faults": (None if explained is None
                                      else len(explained.by_schedule)),
        "deadline_misses_by_host": None if explained is None else len(explained.by_host),
        "deadline_misses_unexplained": (None if explained is None
                                        else len(explained.unexplained)),
        "unexplained_miss_ticks": None if explained is None else explained.unexplained[:100],
    }


def watch(cpu: int, out: Path, *, period_s: float = WATCH_PERIOD_S,
          threshold_s: float = STALL_THRESHOLD_S, duration_s: float | None = None) -> int:
    """Watch ``cpu`` until SIGTERM/SIGINT, ``duration_s`` or the end of the process that
    started it, appending its stalls to ``out``; returns the number of stalls."""
    os.sched_setaffinity(0, {cpu})
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(os.sched_get_priority_max(
        os.SCHED_FIFO)))
    stop = False

    def _stop(_signum: int, _frame: object) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    count = 0
    parent = os.getppid()
    with out.open("a", encoding="utf-8") as handle:
        start = due = time.perf_counter()
        wakeups = 0
        while not stop and (duration_s is None or due - start < duration_s):
            wakeups += 1
            if wakeups % 256 == 0 and os.getppid() != parent:
                break  # whoever started the watcher is gone (killed): no orphan
            due += period_s
            delay = due - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            woke = time.perf_counter()
            if woke - due > threshold_s:
                handle.write(f"{cpu} {due!r} {woke!r}\n")
                handle.flush()
                count += 1
            if woke - due > period_s:
                due = woke  # one record per stall, not one per period it covered
    return count


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m hil.timing.stalls``: one CPU's watcher."""
    parser = argparse.ArgumentParser(prog="python -m hil.timing.stalls",
                                     description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cpu", type=int, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--duration", type=float, default=None, help="s (default: until "
                        "SIGTERM/SIGINT)")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    try:
        watch(args.cpu, args.out, duration_s=args.duration)
    except PermissionError:
        sys.stderr.write("hil.timing.stalls: no permission for SCHED_FIFO (root or "
                         "CAP_SYS_NICE); a watcher at normal priority cannot tell host "
                         "stalls from load\n")
        return 2
    except OSError as exc:
        sys.stderr.write(f"hil.timing.stalls: {exc}\n")
        return 2
    stalls = [st for st in read_stalls(args.out) if st.due_s >= start]
    longest = max((st.length_s for st in stalls), default=0.0)
    sys.stdout.write(f"cpu {args.cpu}: {len(stalls)} stalls > {STALL_THRESHOLD_S * 1e3:g} ms in "
                     f"{time.perf_counter() - start:.1f} s, "
                     f"{sum(st.length_s for st in stalls):.3f} s in all, longest "
                     f"{longest * 1e3:.1f} ms\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
