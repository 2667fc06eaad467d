"""Peer process for the hub tests: answer every Measurement with a GateCommand.

Usage: python _echo_peer.py CHANNEL COUNT [INTERFACE] (default interface: remote).
Prints READY once connected, then for each of COUNT measurements sends
GateCommand(echo=counter, vector=counter % 8); at the end prints the link statistics as
``STATS received accepted corrupt lost duplicate`` and exits 0.
"""

from __future__ import annotations

import sys
import time

from firmware_model.signals import GateCommand, Measurement
from hil.link.bus import make_message, open_bus
from hil.link.codec import Codec
from hil.link.receiver import FrameReceiver


def main() -> int:
    channel, count = sys.argv[1], int(sys.argv[2])
    interface = sys.argv[3] if len(sys.argv) > 3 else "remote"
    codec = Codec()
    rx = FrameReceiver(codec)
    bus = open_bus(interface, channel)
    try:
        print("READY", flush=True)
        answered = 0
        deadline = time.monotonic() + 60.0
        while answered < count and time.monotonic() < deadline:
            msg = bus.recv(1.0)
            if msg is None:
                continue
            frame = rx.handle_message(msg)
            if frame is None or not isinstance(frame.payload, Measurement):
                continue
            c = frame.payload.counter
            bus.send(make_message(*codec.encode_command(GateCommand(c, c % 8))))
            answered += 1
        s = rx.stats
        print(f"STATS {s.received} {s.accepted} {s.corrupt} {s.lost} {s.duplicate}", flush=True)
    finally:
        bus.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
