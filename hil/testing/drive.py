"""`hil drive` for tests: a virtual CiA 402 drive in its own process, on the session's bus.

The pytest plugin's ``hil_drive`` fixture returns a :class:`DriveFactory`; each call starts
one ``hil drive CONFIG --node-id N`` (a fresh embedded hub unless the session names a bus
with ``--hil-interface`` / ``--hil-channel``) and returns a :class:`RunningDrive` whose
``bus`` says where a master connects (``can.Bus(**drive.bus)``) and ``eds`` what it imports.
Everything started is stopped (SIGINT: the run folder is written) when the test ends.
"""

from __future__ import annotations

import signal
import subprocess
import sys
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from hil.canopen.objects import eds_path

if TYPE_CHECKING:
    from pathlib import Path

    from hil.link.hub import EmbeddedHub
    from hil.testing.runner import HilOptions


@dataclass
class RunningDrive:
    """One started ``hil drive``: its node id, bus, EDS and run folder."""

    node_id: int
    bus: dict[str, str]
    """python-can keyword arguments of the drive's bus (``can.Bus(**bus)``)."""
    out: Path
    proc: subprocess.Popen[str]
    eds: str = field(default_factory=lambda: str(eds_path()))

    def stop(self) -> int:
        """SIGINT, wait; the exit code (130: stopped, outputs written)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.communicate()
        return int(self.proc.returncode)


class DriveFactory:
    """``factory(config, node_id=5, sync_clock=False, args=())`` starts a drive."""

    def __init__(self, options: HilOptions, root: Path) -> None:
        self.options = options
        self.root = root
        self.started: list[RunningDrive] = []
        self._hub: EmbeddedHub | None = None

    def _bus(self) -> tuple[list[str], dict[str, str]]:
        o = self.options
        if o.interface and o.interface != "auto":
            kwargs = {"interface": o.interface}
            if o.channel:
                kwargs["channel"] = o.channel
            return o.bus_args(), kwargs
        if self._hub is None:
            from hil.link.hub import EmbeddedHub  # noqa: PLC0415

            self._hub = EmbeddedHub()
            self._hub.start()
        channel = self._hub.channel
        return ["-i", "remote", "-c", channel], {"interface": "remote", "channel": channel}

    def __call__(self, config: str | Path, *, node_id: int = 5, sync_clock: bool = False,
                 args: tuple[str, ...] = ()) -> RunningDrive:
        bus_args, kwargs = self._bus()
        out = self.root / f"drive{len(self.started) + 1}"
        cmd = [sys.executable, "-m", "hil.cli.main", "drive", str(config), "--node-id",
               str(node_id), *bus_args, "--out", str(out), *args]
        if sync_clock:
            cmd.append("--sync-clock")
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        drive = RunningDrive(node_id=node_id, bus=kwargs, out=out, proc=proc)
        self.started.append(drive)
        return drive

    def close(self) -> None:
        """Stop every drive, then the hub."""
        for drive in self.started:
            drive.stop()
        if self._hub is not None:
            self._hub.stop()
