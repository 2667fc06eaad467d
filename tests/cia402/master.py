"""What the CANopen tests share: the drive process, the EDS, a lockstep master."""

from __future__ import annotations

import queue
import signal
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import canopen

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "bench_configs" / "paper_mpc_position_designed.toml"
EDS = ROOT / "dbc" / "hil_drive.eds"
HIL = [sys.executable, "-m", "hil.cli.main"]
NODE = 5


class DriveProcess:
    """``hil drive`` started with ``args``; :meth:`stop` sends SIGINT and waits."""

    def __init__(self, channel: str, out: Path, *args: str, config: Path = CONFIG) -> None:
        self.out = out
        self.proc = subprocess.Popen(
            [*HIL, "drive", str(config), "--node-id", str(NODE), "-i", "remote", "-c",
             channel, "--out", str(out), *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def stop(self) -> tuple[int, str]:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            _, err = self.proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        return self.proc.returncode, err


class Lockstep:
    """A deterministic master on a canopen Network: frames in one order, one SYNC at a time.

    :meth:`sync` sends the given RPDO payloads, then one SYNC, and returns the frame of
    ``cob`` the drive answers it with (a synchronous TPDO), so the physics of a
    ``--sync-clock`` drive and the master never run apart.
    """

    def __init__(self, network: canopen.Network, cob: int) -> None:
        self.network = network
        self.cob = cob
        self.frames: queue.Queue[bytes] = queue.Queue()
        network.subscribe(cob, lambda _id, data, _t: self.frames.put(bytes(data)))

    def sync(self, *rpdos: tuple[int, bytes], timeout: float = 30.0) -> bytes:
        for cob, data in rpdos:
            self.network.send_message(cob, data)
        self.network.send_message(0x80, b"")
        return self.frames.get(timeout=timeout)
