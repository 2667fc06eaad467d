"""Is the machine quiet enough for a real-time figure? Every real-time benchmark asks first.

A wall-clock figure taken beside other work measures the other work: a deadline miss
holds a vector one more period, a host stall takes a CPU from every process. Before it
measures anything, a real-time benchmark calls :func:`require_quiet`, which

- reads ``/proc/stat`` once a second and waits until **every CPU** of this process's
  affinity was at least :data:`MIN_IDLE_SHARE` idle over the last :data:`IDLE_WINDOW_S`
  (idle + iowait of all jiffies; steal time counts as busy: a hypervisor that takes the
  CPU away is load too);
- then, where ``SCHED_FIFO`` is permitted, runs the stall watcher
  (:mod:`hil.timing.stalls`) on every CPU for :data:`STALL_WATCH_S` and asks for no stall
  over :data:`~hil.timing.stalls.STALL_THRESHOLD_S`; where it is not permitted it says so
  and the idle check alone decides;
- waits for both at most ``max_wait_s`` (default :data:`MAX_WAIT_S`, 5 minutes);
- prints what it measured and the load average, and the load average again when the
  benchmark ends; when the machine stays busy it prints ``machine busy: rerun`` and exits
  :data:`BUSY_EXIT` (3) instead of letting the benchmark print a pass/fail figure.

    python -m hil.timing.quiet                   # this machine now: exit 0 quiet, 3 busy
    python -m hil.timing.quiet --max-wait 0      # one 5 s look, no waiting
    HIL_QUIET_MAX_WAIT_S=30 .venv/bin/python benchmarks/bench_pacer.py   # wait 30 s at most
"""

from __future__ import annotations

import argparse
import atexit
import os
import sys
import tempfile
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from hil.timing.stalls import STALL_THRESHOLD_S, StallWatchers

if TYPE_CHECKING:
    from collections.abc import Collection, Mapping, Sequence

MIN_IDLE_SHARE = 0.90
"""Issue 30: at least 90 % of each CPU idle."""
IDLE_WINDOW_S = 5.0
"""Over the last 5 s."""
STALL_WATCH_S = 3.0
"""How long the stall watchers look ("a few seconds")."""
MAX_WAIT_S = 300.0
"""Wait at most 5 minutes for the machine to become quiet."""
BUSY_EXIT = 3
"""The exit code of a benchmark that refused to measure (the host, not the bench, failed)."""
MAX_WAIT_ENV = "HIL_QUIET_MAX_WAIT_S"
"""Environment variable that shortens (or lengthens) the wait of every benchmark."""
SAMPLE_S = 1.0
"""How often ``/proc/stat`` is read while waiting."""

CpuTimes = dict[int, tuple[int, int]]
"""Per CPU number: (idle jiffies, all jiffies) since boot."""


def parse_proc_stat(text: str) -> CpuTimes:
    """The per-CPU ``cpuN`` lines of ``/proc/stat`` as (idle, total) jiffies.

    Fields: user nice system idle iowait irq softirq steal [guest guest_nice]; guest time
    is already inside user/nice (proc(5)), so the total is the first eight; idle is idle +
    iowait.
    """
    out: CpuTimes = {}
    for line in text.splitlines():
        name, _, rest = line.partition(" ")
        if not name.startswith("cpu") or name == "cpu":
            continue
        fields = [int(v) for v in rest.split()[:8]]
        fields += [0] * (8 - len(fields))
        out[int(name[3:])] = (fields[3] + fields[4], sum(fields))
    return out


def read_cpu_times(path: Path = Path("/proc/stat")) -> CpuTimes:
    """The kernel's per-CPU jiffies now."""
    return parse_proc_stat(path.read_text(encoding="ascii"))


def idle_shares(before: CpuTimes, after: CpuTimes, cpus: Collection[int]) -> dict[int, float]:
    """Each CPU's idle share between two readings (0..1; 0 when no jiffy passed on it, a
    CPU that cannot be read counts as busy)."""
    shares: dict[int, float] = {}
    for cpu in cpus:
        if cpu not in before or cpu not in after:
            shares[cpu] = 0.0
            continue
        idle = after[cpu][0] - before[cpu][0]
        total = after[cpu][1] - before[cpu][1]
        shares[cpu] = idle / total if total > 0 else 0.0
    return shares


@dataclass(frozen=True, slots=True)
class QuietVerdict:
    """What the check measured."""

    idle_share: Mapping[int, float]
    """Per CPU, the idle share over the last :data:`IDLE_WINDOW_S` looked at."""
    stalls: int | None
    """Host stalls over the threshold while watching; None when not watched."""
    longest_stall_ms: float | None
    stall_note: str
    """Why stalls were not watched (no SCHED_FIFO), or "" when they were."""
    waited_s: float

    @property
    def idle_ok(self) -> bool:
        """Every CPU idle enough."""
        return bool(self.idle_share) and min(self.idle_share.values()) >= MIN_IDLE_SHARE

    @property
    def quiet(self) -> bool:
        """Idle enough and, where watched, no stall over the threshold."""
        return self.idle_ok and not self.stalls

    def describe(self) -> str:
        """One line for the benchmark's output."""
        idle = ", ".join(f"cpu{c} {s * 100:.1f} %" for c, s in sorted(self.idle_share.items()))
        if self.stalls is None:
            stall = f"stalls not watched ({self.stall_note}): the idle check alone decides"
        else:
            stall = (f"{self.stalls} host stalls > {STALL_THRESHOLD_S * 1e3:g} ms in "
                     f"{STALL_WATCH_S:g} s (longest {self.longest_stall_ms or 0.0:.1f} ms)")
        return (f"quiet-machine check: idle over the last {IDLE_WINDOW_S:g} s {idle} "
                f"(need >= {MIN_IDLE_SHARE * 100:.0f} % each); {stall}; "
                f"waited {self.waited_s:.0f} s")


def load_average() -> str:
    """The load average, as the benchmarks print it before and after."""
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"


def watch_stalls(cpus: Sequence[int], duration_s: float) -> tuple[int | None, float | None, str]:
    """Run the stall watcher on ``cpus`` for ``duration_s``: (stalls, longest ms, "") or
    (None, None, why it could not watch)."""
    with tempfile.TemporaryDirectory(prefix="hil-quiet-") as folder:
        watchers = StallWatchers(Path(folder), cpus)
        watchers.start()
        time.sleep(duration_s)
        ok = watchers.stop()
        if not ok:
            reason = "; ".join(watchers.messages) or "no stall watcher ran"
            return None, None, ("SCHED_FIFO not permitted" if "SCHED_FIFO" in reason
                                else reason)
        stalls = watchers.stalls()
        return len(stalls), max((s.length_s for s in stalls), default=0.0) * 1e3, ""


def check_quiet(max_wait_s: float = MAX_WAIT_S, *,
                cpus: Collection[int] | None = None) -> QuietVerdict:
    """Wait (at most ``max_wait_s`` beyond the first window) until every CPU was idle
    enough over the last window and, where it can be watched, the host does not stall;
    the last verdict (quiet or not)."""
    watched = sorted(os.sched_getaffinity(0) if cpus is None else cpus)
    start = time.monotonic()
    window = round(IDLE_WINDOW_S / SAMPLE_S)
    readings: deque[CpuTimes] = deque([read_cpu_times()], maxlen=window + 1)
    while True:
        time.sleep(SAMPLE_S)
        readings.append(read_cpu_times())
        if len(readings) <= window:
            continue  # the first full window
        shares = idle_shares(readings[0], readings[-1], watched)
        verdict = QuietVerdict(shares, None, None, "the CPUs were busy first",
                               time.monotonic() - start)
        if verdict.idle_ok:
            stalls, longest, note = watch_stalls(watched, STALL_WATCH_S)
            readings.append(read_cpu_times())  # the watch's seconds count towards the idle window
            shares = idle_shares(readings[0], readings[-1], watched)
            verdict = QuietVerdict(shares, stalls, longest, note, time.monotonic() - start)
            if verdict.quiet:
                return verdict
        if time.monotonic() - start - IDLE_WINDOW_S >= max_wait_s:
            return verdict


def max_wait_from_env(default: float = MAX_WAIT_S) -> float:
    """:data:`MAX_WAIT_ENV` as seconds (a bad value is refused: exit 2)."""
    raw = os.environ.get(MAX_WAIT_ENV)
    if raw is None:
        return default
    try:
        value = float(raw)
    except ValueError:
        value = -1.0
    if not 0.0 <= value <= 3600.0:
        sys.stderr.write(f"{MAX_WAIT_ENV}={raw!r}: must be a number of seconds, 0..3600\n")
        raise SystemExit(2)
    return value


def require_quiet(max_wait_s: float | None = None, *, out: TextIO | None = None) -> QuietVerdict:
    """The benchmarks' gate: print the load average and the check; exit :data:`BUSY_EXIT`
    with ``machine busy: rerun`` when the machine stays busy, else return the verdict and
    print the load average again when the process ends."""
    stream = sys.stdout if out is None else out
    wait = max_wait_from_env() if max_wait_s is None else max_wait_s
    stream.write(f"before: {load_average()}\n")
    stream.flush()
    verdict = check_quiet(wait)
    stream.write(verdict.describe() + "\n")
    if not verdict.quiet:
        stream.write(f"machine busy: rerun (after: {load_average()})\n")
        stream.flush()
        raise SystemExit(BUSY_EXIT)
    stream.flush()
    atexit.register(lambda: stream.write(f"after: {load_average()}\n"))
    return verdict


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m hil.timing.quiet``: the check alone."""
    parser = argparse.ArgumentParser(prog="python -m hil.timing.quiet", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--max-wait", type=float, default=None, metavar="S",
                        help=f"wait at most S s for quiet (default {MAX_WAIT_S:g}, or "
                             f"${MAX_WAIT_ENV})")
    args = parser.parse_args(argv)
    if args.max_wait is not None and not 0.0 <= args.max_wait <= 3600.0:
        parser.error("--max-wait must be 0..3600 s")
    require_quiet(args.max_wait)
    sys.stdout.write("machine quiet\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
