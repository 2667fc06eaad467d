"""Per-hop timestamps of the control loop's round trip and the latency budget built from them.

In real time each node keeps, per control cycle, the wall-clock instants (``perf_counter``
seconds, ``CLOCK_MONOTONIC``: one time base for every process of the machine) it already
passes on its way, in preallocated lists (one list store per value, no allocation per
tick) for the first :data:`HOP_CYCLES` cycles (memory bounded however long the run:
about 32 bytes a value), and writes them once at the end (``plant_hops.npz``,
``firmware_hops.npz`` in the run's ``nodes/`` folder):

=============  ======================================================================
plant          ``tick`` (the pacer released tick k), ``sent`` (measurement k handed to
               the bus), ``cmd_stamp`` (the command's frame timestamp, see below),
               ``cmd_arrived`` (the plant's loop picked the command up)
firmware       ``counter`` (the measurement's 8-bit counter), ``meas_stamp``, ``rx``
               (the firmware's loop picked measurement k up), ``stepped`` (the
               controller step returned), ``sent`` (the command handed to the bus)
=============  ======================================================================

A frame's timestamp (``can.Message.timestamp``, ``time.time()`` seconds) is taken by the
transport: on the embedded python-can-remote hub it is the instant the hub took the frame
in from its sender (its virtual bus stamps each frame before queueing it to the other
clients), so a "pick-up" hop there includes the hub's relay out to the receiver; on
``udp_multicast`` and SocketCAN it is the kernel's receive time at the receiving socket.
Each node records ``time.time() - perf_counter()`` once, which puts the stamps on the
``perf_counter`` axis.

:func:`hop_budget` joins both nodes by measurement index and splits each round trip
(measurement sent → command picked up, the plant's ``latency_us``) into hops that add up
to it exactly:

``meas_to_stamp``     plant send → transport stamp (the hub taking it in, or the wire)
``fw_pickup``         stamp → the firmware's loop has it
``fw_step``           the controller step
``fw_send``           encoding and sending the command
``cmd_to_stamp``      firmware send → transport stamp of the command
``plant_pickup``      stamp → the plant's loop has it (the pacer polls while it spins)

``plant_send`` (tick → measurement sent) precedes the round trip and is shown apart.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from pathlib import Path

HOP_CYCLES = 1 << 16
"""Cycles a node keeps per-hop timestamps of (the first ones): 65 536 cover the full paper
cycle at any time scale and 11 minutes of real time at a 10 ms wall period."""
PLANT_HOPS = "plant_hops.npz"
FIRMWARE_HOPS = "firmware_hops.npz"
PLANT_COLUMNS = ("tick", "sent", "cmd_stamp", "cmd_arrived")
FIRMWARE_COLUMNS = ("counter", "meas_stamp", "rx", "stepped", "sent")
HOPS = ("meas_to_stamp", "fw_pickup", "fw_step", "fw_send", "cmd_to_stamp", "plant_pickup")
HOP_LABELS = {
    "plant_send": "plant: tick -> measurement sent",
    "meas_to_stamp": "measurement: plant send -> transport stamp",
    "fw_pickup": "firmware: stamp -> picked up",
    "fw_step": "firmware: controller step",
    "fw_send": "firmware: encode + send command",
    "cmd_to_stamp": "command: firmware send -> transport stamp",
    "plant_pickup": "plant: stamp -> picked up",
}


def clock_offset() -> float:
    """``time.time() - time.perf_counter()`` (s), bracketed to well under a microsecond."""
    best = math.inf
    offset = 0.0
    for _ in range(5):
        a = time.perf_counter()
        wall = time.time()
        b = time.perf_counter()
        if b - a < best:
            best = b - a
            offset = wall - (a + b) / 2
    return offset


class HopTrace:
    """Preallocated per-cycle timestamp columns of one node (NaN: not reached).

    Examples
    --------
    >>> trace = HopTrace(("a", "b"), 3)
    >>> trace.columns[0][1] = 2.5
    >>> trace.columns[0][:2]
    [nan, 2.5]
    """

    def __init__(self, names: tuple[str, ...], capacity: int) -> None:
        self.names = names
        self.capacity = capacity
        self.columns: list[list[float]] = [[math.nan] * capacity for _ in names]
        self.offset_s = clock_offset()

    def save(self, path: Path, rows: int) -> None:
        """Write the first ``rows`` rows and the clock offset to ``path`` (.npz)."""
        rows = max(0, min(rows, self.capacity))
        arrays = {name: np.asarray(col[:rows], dtype=np.float64)
                  for name, col in zip(self.names, self.columns, strict=True)}
        with path.open("wb") as fh:
            np.savez(fh, offset_s=np.float64(self.offset_s), **arrays)  # type: ignore[arg-type]


def load(path: Path) -> dict[str, np.ndarray]:
    """A saved :class:`HopTrace` as ``name -> array`` (plus ``offset_s``)."""
    with np.load(path) as data:
        return {name: np.asarray(data[name]) for name in data.files}


def _unwrap(counters: np.ndarray) -> np.ndarray:
    """8-bit measurement counters, in arrival order, to measurement indices."""
    out = np.empty(counters.shape[0], dtype=np.int64)
    k = -1
    prev = -1
    for i, c in enumerate(counters.astype(np.int64)):
        k = int(c) if prev < 0 else k + ((int(c) - prev) & 0xFF)
        prev = int(c)
        out[i] = k
    return out


def hop_table(plant: dict[str, np.ndarray],
              firmware: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per answered cycle: each hop (µs), ``latency`` (µs) and the cycle index ``k``.

    Only cycles the firmware answered and whose command the plant picked up count;
    the hops of each cycle add up to its ``latency`` (to rounding).
    """
    p_off = float(plant["offset_s"])
    f_off = float(firmware["offset_s"])
    ks = _unwrap(firmware["counter"])
    n = plant["tick"].shape[0]
    keep = (ks >= 0) & (ks < n)
    ks, rows = ks[keep], np.nonzero(keep)[0]
    # a repeated index (a duplicate frame) keeps its first row
    ks, first = np.unique(ks, return_index=True)
    rows = rows[first]
    sent = plant["sent"][ks]
    arrived = plant["cmd_arrived"][ks]
    cmd_stamp = plant["cmd_stamp"][ks] - p_off
    meas_stamp = firmware["meas_stamp"][rows] - f_off
    rx, stepped, fsent = (firmware[c][rows] for c in ("rx", "stepped", "sent"))
    hops = {
        "plant_send": sent - plant["tick"][ks],
        "meas_to_stamp": meas_stamp - sent,
        "fw_pickup": rx - meas_stamp,
        "fw_step": stepped - rx,
        "fw_send": fsent - stepped,
        "cmd_to_stamp": cmd_stamp - fsent,
        "plant_pickup": arrived - cmd_stamp,
    }
    ok = np.isfinite(arrived) & np.isfinite(sent) & np.isfinite(fsent)
    for v in hops.values():
        ok &= np.isfinite(v)
    table = {name: v[ok] * 1e6 for name, v in hops.items()}
    table["latency"] = (arrived - sent)[ok] * 1e6
    table["k"] = ks[ok].astype(np.float64)
    return table


def hop_budget(table: dict[str, np.ndarray]) -> dict[str, Any]:
    """p50 / p99 / max of each hop, and the mean of each over the slowest 1 % of cycles.

    The tail share answers "where does the p99 latency go": over the cycles whose latency
    is at or above its p99, the mean of each hop (they add up to the mean tail latency).
    """
    lat = table["latency"]
    if lat.size == 0:
        return {"cycles": 0, "hops": {}}
    tail = lat >= np.percentile(lat, 99)
    out: dict[str, Any] = {"cycles": int(lat.size), "hops": {}}
    for name in ("plant_send", *HOPS, "latency"):
        v = table[name]
        out["hops"][name] = {
            "p50_us": float(np.percentile(v, 50)),
            "p99_us": float(np.percentile(v, 99)),
            "max_us": float(v.max()),
            "tail_mean_us": float(v[tail].mean()),
        }
    return out


def format_budget(budget: dict[str, Any]) -> list[str]:
    """The budget as printable lines (one per hop)."""
    hops = budget["hops"]
    if not hops:
        return ["per-hop budget: no answered cycle"]
    lines = [f"per-hop latency budget over {budget['cycles']} answered cycles (wall µs):",
             f"  {'hop':44} {'p50':>8} {'p99':>8} {'max':>9} {'slowest 1 %':>12}"]
    for name in ("plant_send", *HOPS, "latency"):
        h = hops[name]
        label = "round trip (= sum of the hops above plant send)" if name == "latency" \
            else HOP_LABELS[name]
        lines.append(f"  {label:44} {h['p50_us']:8.1f} {h['p99_us']:8.1f} "
                     f"{h['max_us']:9.1f} {h['tail_mean_us']:12.1f}")
    return lines
