"""Heartbeats from the kernel's broadcast manager (BCM): python-can's socketcan send_periodic."""

from __future__ import annotations

import itertools
import statistics
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    from collections.abc import Callable

pytestmark = pytest.mark.vcan

PERIOD = 0.005  # 200 Hz
N_SEQ = 256  # one BCM sequence = the heartbeat's 8-bit Counter 0..255
N_SENT = 300  # crosses the counter wrap


def heartbeats(db: Any, name: str, n: int, state: int = 2) -> list[Any]:
    import can

    msg = db.get_message_by_name(name)
    frames = []
    for k in range(n):
        values = {s.name: 0 for s in msg.signals}
        values.update(Role=1, State=state, DbcHash=0xBEEF, Counter=k, Uptime=round(k * PERIOD, 2))
        data = msg.encode(values, scaling=True, strict=True)
        frames.append(can.Message(arbitration_id=msg.frame_id, is_extended_id=False, data=data))
    return frames


def bcm_ops() -> str:
    """The kernel's own list of BCM operations (procfs), for every BCM socket."""
    out = []
    for f in Path("/proc/net/can-bcm").glob("*"):
        try:
            out.append(f.read_text())
        except OSError:
            pass
    return "\n".join(out)


def collect(rx: Any, until_quiet: float, limit: float) -> list[Any]:
    got: list[Any] = []
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        msg = rx.recv(timeout=until_quiet)
        if msg is None:
            break
        got.append(msg)
    return got


def test_send_periodic_is_kernel_bcm_with_exact_count_and_counters(
    open_bus: Callable[..., Any], hil_dbc: Any, vcan_channel: str, timing_slack: float
) -> None:
    from can.broadcastmanager import ThreadBasedCyclicSendTask
    from can.interfaces.socketcan.socketcan import CyclicSendTask

    hb = hil_dbc.get_message_by_name("PlantHeartbeat")
    frames = heartbeats(hil_dbc, "PlantHeartbeat", N_SEQ)
    tx = open_bus()
    rx = open_bus(can_filters=[{"can_id": hb.frame_id, "can_mask": 0x7FF, "extended": False}])

    duration = N_SENT * PERIOD
    expected = int(duration / PERIOD)  # python-can's own count for the BCM (TX_SETUP count)
    task = tx.send_periodic(frames, period=PERIOD, duration=duration)
    try:
        # the kernel BCM runs it, not a Python thread
        assert isinstance(task, CyclicSendTask), type(task)
        assert not isinstance(task, ThreadBasedCyclicSendTask)
        # and the kernel lists it among its BCM tx operations: "tx_op: <task id> vcan0 [256] ..."
        ops = bcm_ops()
        assert f"tx_op: {task.task_id:03X} {vcan_channel} [{N_SEQ}]" in ops, ops
        got = collect(
            rx, until_quiet=max(1.0, 40 * PERIOD * timing_slack), limit=120 * timing_slack
        )
    finally:
        task.stop()

    # exact: the BCM sends `count` frames, cycling the 256-frame sequence: consecutive counters
    assert len(got) == expected
    decoded = [hb.decode(m.data, decode_choices=False) for m in got]
    assert [d["Counter"] for d in decoded] == [k % N_SEQ for k in range(expected)]
    assert all(bytes(m.data) == bytes(frames[k % N_SEQ].data) for k, m in enumerate(got))
    assert {(d["Role"], d["State"], d["DbcHash"]) for d in decoded} == {(1, 2, 0xBEEF)}

    # timing, from the kernel's receive timestamps: the BCM timer, not Python's scheduling
    gaps = [b.timestamp - a.timestamp for a, b in itertools.pairwise(got)]
    med = statistics.median(gaps)
    span = got[-1].timestamp - got[0].timestamp
    print(
        f"\nBCM {expected} frames: median period {med * 1e3:.3f} ms (nominal {PERIOD * 1e3} ms), "
        f"min {min(gaps) * 1e3:.3f} max {max(gaps) * 1e3:.3f} ms, span {span:.3f} s"
    )
    tol = 0.1 if timing_slack <= 1 else 0.5
    assert abs(med - PERIOD) <= tol * PERIOD
    assert span == pytest.approx((expected - 1) * PERIOD, rel=0.2 * max(1.0, timing_slack / 2))


def test_bcm_heartbeat_modify_and_stop(
    open_bus: Callable[..., Any], hil_dbc: Any, vcan_channel: str, timing_slack: float
) -> None:
    from can.interfaces.socketcan.socketcan import CyclicSendTask

    hb = hil_dbc.get_message_by_name("FirmwareHeartbeat")
    first = heartbeats(hil_dbc, "FirmwareHeartbeat", 16, state=2)
    second = heartbeats(hil_dbc, "FirmwareHeartbeat", 16, state=3)
    tx = open_bus()
    rx = open_bus(can_filters=[{"can_id": hb.frame_id, "can_mask": 0x7FF, "extended": False}])

    task = tx.send_periodic(first, period=PERIOD)  # no duration: runs until stopped
    assert isinstance(task, CyclicSendTask)
    op = f"tx_op: {task.task_id:03X} {vcan_channel} [16]"
    assert op in bcm_ops()
    try:
        # wait for two whole sequences of the first data
        before = [rx.recv(timeout=10 * timing_slack) for _ in range(32)]
        assert all(m is not None for m in before)
        task.modify_data(second)  # the kernel swaps the data in place (TX_SETUP, same task)
        # the next 128 frames (0.64 s): some queued ones still carry the old data, then the new
        after = [rx.recv(timeout=10 * timing_slack) for _ in range(128)]
        assert all(m is not None for m in after)
    finally:
        task.stop()
    assert op not in bcm_ops()  # deleted from the kernel
    quiet = collect(rx, until_quiet=max(0.5, 100 * PERIOD * timing_slack), limit=30 * timing_slack)

    old = {bytes(m.data) for m in first}
    new = {bytes(m.data) for m in second}
    states = [hb.decode(m.data, decode_choices=False)["State"] for m in before + after]
    assert {bytes(m.data) for m in before} <= old
    assert all(bytes(m.data) in old | new for m in after)
    # after the switch only the new data, and once switched it never goes back
    switch = states.index(3)
    assert states[switch:] == [3] * (len(states) - switch)
    assert len(after) - (switch - len(before)) >= 16, "fewer than one sequence of new frames"
    counters = [hb.decode(m.data, decode_choices=False)["Counter"] for m in before + after]
    assert all((b - a) % 16 == 1 for a, b in itertools.pairwise(counters)), counters
    # stopped: the kernel sends nothing more (at most one frame already on its way)
    assert len(quiet) <= 1, quiet
