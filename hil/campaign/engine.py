"""Tasks on an executor seam: submission, progress, retries of lost runs, Ctrl-C.

A task's exception the seam calls infrastructure (a pool worker killed, a Dask worker lost
more often than Dask retries, the scheduler gone) means its run was lost: the engine renews
the executor and resubmits the lost tasks up to ``retries`` times, then reports them as
infrastructure failures. Any other exception is the run's own failure, never retried. On
Ctrl-C the executor is released at once and :class:`KeyboardInterrupt` propagates; the
outcomes handed to ``on_done`` so far are the campaign's finished runs.
"""

from __future__ import annotations

import queue
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from collections.abc import Sequence
    from concurrent.futures import Future

    from hil.campaign.executors import Seam


@dataclass(frozen=True, slots=True)
class Task:
    """One call ``fn(*args)`` known by ``key``."""

    key: str
    fn: Callable[..., dict[str, Any]]
    args: tuple[Any, ...]


@dataclass(frozen=True, slots=True)
class Outcome:
    """How a task ended: its value, or its error and whether the infrastructure lost it."""

    key: str
    value: dict[str, Any] | None
    error: str = ""
    infrastructure: bool = False
    attempts: int = 1


ProgressFn = Callable[[int, int, int], None]
"""``progress(done, failed, total)``."""


def _describe(exc: BaseException) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _drain(finished: queue.SimpleQueue[Future[dict[str, Any]]], *,
           timeout: float) -> list[Future[dict[str, Any]]]:
    """The futures that ended: at least one, waiting up to ``timeout`` (none after it)."""
    try:
        done = [finished.get(timeout=timeout)]
    except queue.Empty:
        return []
    while True:
        try:
            done.append(finished.get_nowait())
        except queue.Empty:
            return done


def run_tasks(seam: Seam, tasks: Sequence[Task], *, retries: int,
              on_done: Callable[[Outcome], None], progress: ProgressFn | None = None,
              failed: Callable[[Outcome], bool] = lambda o: o.value is None) -> list[Outcome]:
    """Run every task on ``seam``; each outcome goes to ``on_done`` as it arrives."""
    outcomes: list[Outcome] = []
    total = len(tasks)
    n_failed = 0
    todo = list(tasks)
    attempt = 1
    interrupted = False
    try:
        while todo:
            executor = seam.executor()
            futures: dict[Future[dict[str, Any]], Task] = {}
            lost: list[tuple[Task, BaseException]] = []
            for task in todo:
                try:
                    futures[executor.submit(task.fn, *task.args)] = task
                except Exception as exc:
                    if not seam.is_infrastructure(exc):
                        raise
                    lost.append((task, exc))
            # each future puts itself on a queue when it ends: a completion costs the parent
            # O(1), where concurrent.futures.wait() installs a waiter on every pending future
            # per call (O(n) each, O(n^2) over a campaign of thousands of runs)
            finished: queue.SimpleQueue[Future[dict[str, Any]]] = queue.SimpleQueue()
            for fut in futures:
                fut.add_done_callback(finished.put)
            remaining = len(futures)
            last = 0.0
            while remaining:
                done = _drain(finished, timeout=0.5)
                remaining -= len(done)
                for fut in done:
                    task = futures[fut]
                    try:
                        outcome = Outcome(task.key, fut.result(), attempts=attempt)
                    except BaseException as exc:
                        if isinstance(exc, KeyboardInterrupt):
                            raise
                        if seam.is_infrastructure(exc):
                            lost.append((task, exc))
                            continue
                        outcome = Outcome(task.key, None, _describe(exc), attempts=attempt)
                    outcomes.append(outcome)
                    n_failed += failed(outcome)
                    on_done(outcome)
                now = time.monotonic()
                if progress is not None and (done or now - last > 1.0):
                    progress(len(outcomes), n_failed, total)
                    last = now
            if not lost:
                break
            if attempt > retries:
                for task, why in lost:
                    outcome = Outcome(task.key, None, f"lost after {attempt} attempt"
                                      f"{'s' * (attempt > 1)}: {_describe(why)}",
                                      infrastructure=True, attempts=attempt)
                    outcomes.append(outcome)
                    n_failed += 1
                    on_done(outcome)
                break
            attempt += 1
            seam.renew()
            todo = [task for task, _exc in lost]
        if progress is not None:
            progress(len(outcomes), n_failed, total)
    except BaseException:
        interrupted = True
        raise
    finally:
        seam.close(interrupted=interrupted)
    return outcomes
