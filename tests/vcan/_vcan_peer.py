"""Second process for the vcan tests (run as a script; the tests also import it by path).

    python _vcan_peer.py echo CHANNEL               answer every request frame, then report
    python _vcan_peer.py dbc-send CHANNEL DBC ROUNDS PERIOD_S   send DBC-encoded frames

Only python-can and cantools: nothing from the bench, so it stays cheap to import in the VM.
Prints ``READY`` on stdout once its socket is bound (frames sent after that are not lost).
"""

from __future__ import annotations

import random
import sys
import time
from typing import Any

# Request / reply identifiers of the echo protocol (11-bit and 29-bit ranges).
REQ_STD, REP_STD = 0x100, 0x200  # + (seq % 64)
REQ_EXT, REP_EXT = 0x1000000, 0x2000000  # + seq
STOP_ID, REPORT_ID = 0x7F0, 0x7F1
STD_SLOTS = 64


def request_frame(seq: int) -> tuple[int, bool, bytes]:
    """The seq-th request: (arbitration id, extended, data). Every DLC 0..8, both ID formats."""
    dlc = seq % 9
    data = bytes((seq * 7 + k * 13 + (seq >> 8)) & 0xFF for k in range(dlc))
    if seq % 5 == 4:
        return REQ_EXT + seq, True, data
    return REQ_STD + seq % STD_SLOTS, False, data


def reply_id(req_id: int, extended: bool) -> int:
    return REP_EXT + (req_id - REQ_EXT) if extended else REP_STD + (req_id - REQ_STD)


def dbc_frames(
    db: Any, rounds: int, seed: int = 20261212
) -> list[tuple[int, bytes, dict[str, int | float]]]:
    """Deterministic frames for every DBC message: raw signal values drawn in range, so that
    decoding the bytes is exact. Counters count up per message (wrapping at their width)."""
    rng = random.Random(seed)
    out: list[tuple[int, bytes, dict[str, int | float]]] = []
    counters: dict[int, int] = {}
    for r in range(rounds):
        for msg in sorted(db.messages, key=lambda m: m.frame_id):
            values: dict[str, int | float] = {}
            for sig in msg.signals:
                if sig.name == "Counter":
                    n = counters.get(msg.frame_id, 0)
                    counters[msg.frame_id] = n + 1
                    values[sig.name] = n % (1 << sig.length)
                    continue
                if sig.is_float:
                    values[sig.name] = float(rng.randint(-(1 << 20), 1 << 20)) / 64.0
                    continue
                lo_raw = -(1 << (sig.length - 1)) if sig.is_signed else 0
                hi_raw = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
                # keep inside the DBC's physical [min, max] where one is given
                if sig.minimum is not None:
                    lo_raw = max(lo_raw, int(-(-(sig.minimum - sig.offset) // sig.scale)))
                if sig.maximum is not None:
                    hi_raw = min(hi_raw, int((sig.maximum - sig.offset) // sig.scale))
                raw = rng.randint(lo_raw, hi_raw) if r else (lo_raw if msg.frame_id % 2 else hi_raw)
                values[sig.name] = raw
            data = msg.encode(values, scaling=False, strict=False)
            out.append((msg.frame_id, bytes(data), values))
    return out


def _bus(channel: str, filters: list[dict[str, Any]] | None = None) -> Any:
    import can

    return can.Bus(interface="socketcan", channel=channel, ignore_config=True, can_filters=filters)


def echo(channel: str) -> int:
    import can

    filters = [
        {"can_id": REQ_STD, "can_mask": 0x7C0, "extended": False},
        {"can_id": REQ_EXT, "can_mask": 0x1F000000, "extended": True},
        {"can_id": STOP_ID, "can_mask": 0x7FF, "extended": False},
    ]
    bus = _bus(channel, filters)
    print("READY", flush=True)
    n = 0
    try:
        while True:
            msg = bus.recv(timeout=600)
            if msg is None:
                print("echo peer: no request for 600 s", file=sys.stderr)
                return 3
            if msg.arbitration_id == STOP_ID and not msg.is_extended_id:
                bus.send(
                    can.Message(
                        arbitration_id=REPORT_ID,
                        is_extended_id=False,
                        data=n.to_bytes(4, "little"),
                    )
                )
                return 0
            n += 1
            bus.send(
                can.Message(
                    arbitration_id=reply_id(msg.arbitration_id, msg.is_extended_id),
                    is_extended_id=msg.is_extended_id,
                    dlc=msg.dlc,
                    data=msg.data,
                )
            )
    finally:
        bus.shutdown()


def dbc_send(channel: str, dbc: str, rounds: int, period: float) -> int:
    import can
    import cantools

    db = cantools.database.load_file(dbc)
    frames = dbc_frames(db, rounds)
    bus = _bus(channel, [{"can_id": 0, "can_mask": 0x7FF, "extended": True}])  # receive nothing
    print("READY", flush=True)
    try:
        nxt = time.perf_counter()
        for frame_id, data, _ in frames:
            bus.send(can.Message(arbitration_id=frame_id, is_extended_id=False, data=data))
            nxt += period
            delay = nxt - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
    finally:
        bus.shutdown()
    print(f"SENT {len(frames)}", flush=True)
    return 0


def main(argv: list[str]) -> int:
    if len(argv) == 2 and argv[0] == "echo":
        return echo(argv[1])
    if len(argv) == 5 and argv[0] == "dbc-send":
        return dbc_send(argv[1], argv[2], int(argv[3]), float(argv[4]))
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
