"""A node's disk writes run off its control loop (``hil.store.records.BackgroundWriter``):
a write the kernel holds up does not hold up the loop, writes land in order, and a write
that fails is reported to the loop at its next flush, with the rows before it kept."""

from __future__ import annotations

import threading
import time
from functools import partial
from typing import TYPE_CHECKING

import numpy as np
import pytest

from hil.errors import DiskFullError
from hil.store.records import BackgroundWriter, FileTable, TableWriter

if TYPE_CHECKING:
    from pathlib import Path


def test_a_held_up_write_does_not_hold_up_the_submitter_and_writes_keep_their_order(
        tmp_path: Path) -> None:
    table = TableWriter(tmp_path / "t.f64", 2)
    writer = BackgroundWriter("test")
    release = threading.Event()
    def held() -> None:
        release.wait()

    writer.submit(held)  # a write the kernel holds up (a slow disk)
    t0 = time.perf_counter()
    for i in range(100):
        writer.submit(partial(table.append, np.array([[i, -i]], dtype=np.float64)))
    handed_over_s = time.perf_counter() - t0
    assert table.rows == 0  # nothing written while the first write is held
    release.set()
    writer.wait()
    writer.close()
    table.close()
    # 100 hand-overs took no write's time (each is a queue put, microseconds; the bound is
    # 1000x that and still far below one held-up write)
    assert handed_over_s < 0.1
    rows = FileTable(tmp_path / "t.f64", 2).read(0, 100)
    assert np.array_equal(rows[:, 0], np.arange(100.0))
    assert np.array_equal(rows[:, 1], -np.arange(100.0))


def test_a_failed_write_is_raised_at_the_next_submit_and_the_writes_after_it_skipped(
        tmp_path: Path) -> None:
    writer = BackgroundWriter("test")
    done: list[int] = []

    def full() -> None:
        raise DiskFullError("cannot write x: No space left on device")

    writer.submit(lambda: done.append(1))
    writer.submit(full)
    writer.submit(lambda: done.append(2))  # after the failure: skipped
    with pytest.raises(DiskFullError, match="No space left"):
        writer.wait()
    with pytest.raises(DiskFullError):
        writer.submit(lambda: done.append(3))
    writer.close()
    assert done == [1]


def test_close_finishes_what_was_handed_over(tmp_path: Path) -> None:
    writer = BackgroundWriter("test")
    done: list[int] = []
    def slow(i: int) -> None:
        time.sleep(0.001)
        done.append(i)

    for i in range(10):
        writer.submit(partial(slow, i))
    writer.close()
    assert done == list(range(10))
    writer.close()  # idempotent


def test_a_write_run_here_comes_after_every_write_handed_over() -> None:
    """``run(background=False)`` (a node's last flush) waits for the writes handed over."""
    writer = BackgroundWriter("test")
    done: list[int] = []

    def slow() -> None:
        time.sleep(0.05)
        done.append(1)

    writer.run(slow, background=True)
    writer.run(partial(done.append, 2), background=False)
    assert done == [1, 2]
    writer.close()
