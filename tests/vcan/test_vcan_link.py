"""Two processes on the kernel's vcan0: frames cross intact, in order, none lost."""

from __future__ import annotations

import statistics
import time
from typing import TYPE_CHECKING, Any

import pytest

from .conftest import start_peer

if TYPE_CHECKING:
    from collections.abc import Callable
    from types import ModuleType

pytestmark = pytest.mark.vcan

N_FRAMES = 600
WINDOW = 16  # requests in flight: well inside any socket buffer, so a loss is a real loss


def test_send_receive_between_two_processes(
    open_bus: Callable[..., Any], vcan_channel: str, vcan_peer: ModuleType, timing_slack: float
) -> None:
    import can

    p = vcan_peer
    bus = open_bus(
        can_filters=[
            {"can_id": p.REP_STD, "can_mask": 0x7C0, "extended": False},
            {"can_id": p.REP_EXT, "can_mask": 0x1F000000, "extended": True},
            {"can_id": p.REPORT_ID, "can_mask": 0x7FF, "extended": False},
        ]
    )
    assert type(bus).__name__ == "SocketcanBus"
    peer = start_peer(["echo", vcan_channel], ready_timeout=120 * timing_slack)
    try:
        sent_at: dict[int, float] = {}
        rtts: list[float] = []
        replies: list[Any] = []
        next_seq = 0
        t0 = time.perf_counter()
        deadline = time.monotonic() + 60 * timing_slack
        while len(replies) < N_FRAMES:
            while next_seq < N_FRAMES and next_seq - len(replies) < WINDOW:
                arb, ext, data = p.request_frame(next_seq)
                sent_at[next_seq] = time.perf_counter()
                bus.send(can.Message(arbitration_id=arb, is_extended_id=ext, data=data))
                next_seq += 1
            msg = bus.recv(timeout=max(0.0, deadline - time.monotonic()))
            assert msg is not None, f"no reply after {len(replies)} of {N_FRAMES}"
            rtts.append(time.perf_counter() - sent_at[len(replies)])
            replies.append(msg)
        elapsed = time.perf_counter() - t0

        # exact: every reply, in order, with the request's data, DLC and ID format
        for seq, msg in enumerate(replies):
            arb, ext, data = p.request_frame(seq)
            assert (msg.arbitration_id, msg.is_extended_id, bytes(msg.data), msg.dlc) == (
                p.reply_id(arb, ext),
                ext,
                data,
                len(data),
            ), f"reply {seq}"
            assert not msg.is_error_frame
            assert not msg.is_remote_frame
            assert msg.channel == vcan_channel

        bus.send(can.Message(arbitration_id=p.STOP_ID, is_extended_id=False, data=b""))
        report = bus.recv(timeout=30 * timing_slack)
        assert report is not None
        assert report.arbitration_id == p.REPORT_ID
        assert int.from_bytes(report.data, "little") == N_FRAMES  # the peer saw each once
        assert bus.recv(timeout=0.2) is None  # nothing extra
        assert peer.wait(timeout=30 * timing_slack) == 0
    finally:
        if peer.poll() is None:
            peer.kill()
        _, err = peer.communicate(timeout=30)
    assert err.strip() == "", err

    med = statistics.median(rtts)
    print(
        f"\n{N_FRAMES} round trips in {elapsed:.2f} s: median {med * 1e6:.0f} us, "
        f"max {max(rtts) * 1e3:.1f} ms"
    )
    # the round trip's time is a benchmark's figure (`hil probe`, benchmarks/quiet_suite.sh
    # step 08), not this test's: it doubled in the VM when its host was slower (71 ms)


def test_frames_are_kernel_timestamped_and_monotonic(
    open_bus: Callable[..., Any], timing_slack: float
) -> None:
    import can

    tx = open_bus()
    rx = open_bus(can_filters=[{"can_id": 0x333, "can_mask": 0x7FF, "extended": False}])
    # Linux turns receive timestamping on through a deferred static key when the first
    # socket asks for it; a frame queued before that has no stamp and gets the time of its
    # recvmsg() instead (seen once in the emulated VM: the first of 50 frames 10 ms "late").
    # One frame through first, so the 50 measured ones are all stamped on arrival.
    tx.send(can.Message(arbitration_id=0x333, is_extended_id=False, data=[0xFF]))
    assert rx.recv(timeout=10 * timing_slack) is not None
    time.sleep(0.05 * timing_slack)
    before = time.time()
    for k in range(50):
        tx.send(can.Message(arbitration_id=0x333, is_extended_id=False, data=[k]))
    got = [rx.recv(timeout=10 * timing_slack) for _ in range(50)]
    after = time.time()
    assert all(m is not None for m in got)
    assert [m.data[0] for m in got] == list(range(50))
    stamps = [m.timestamp for m in got]
    assert stamps == sorted(stamps)
    assert before - 1.0 <= stamps[0]
    assert stamps[-1] <= after + 1.0
