"""Recording frames with python-can's writers (``can.Logger``): .blf .asc .log .csv .trc
.db .mf4 (.mf4 needs the optional ``asammdf``: ``pip install 'pmsm-hil-bench[mf4]'``).

A :class:`Recording` is fed frame by frame by its owner (the bench's monitor, a node), so
it can stamp each frame with **simulated time** (``LogTime.SIM``: measurement k and every
frame after it until measurement k+1 carry k x the control period, so ``cantools plot``
shows the physics' time axis) or keep **wall time** (``LogTime.WALL``). It closes its
writer exactly once, whatever path ends the run (python-can's ``Notifier.stop`` already
stops its listeners: stopping a BLF writer a second time raises "I/O operation on closed
file", which is why the writer is never handed to a notifier here).
"""

from __future__ import annotations

import enum
import importlib.util
import logging
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

import can

from hil.errors import ConfigError

if TYPE_CHECKING:
    from types import TracebackType

logger = logging.getLogger(__name__)

FORMATS: dict[str, str] = {
    ".blf": "Vector binary logging format",
    ".asc": "Vector ASCII",
    ".log": "candump -L (can-utils)",
    ".csv": "python-can CSV",
    ".trc": "PEAK trace",
    ".db": "SQLite",
    ".mf4": "ASAM MDF 4 (needs asammdf)",
}
"""Suffix -> format of every writer ``--log`` takes (python-can's ``can.Logger`` picks it)."""


class LogTime(enum.Enum):
    """Timestamps of a recording."""

    SIM = "sim"
    """Simulated time: measurement k at k x control period (lockstep default)."""
    WALL = "wall"
    """Wall-clock time (POSIX seconds, as the bus stamps frames; real-time default)."""


def check_log_path(path: str | Path) -> Path:
    """Validate a ``--log`` file before anything starts (suffix known, writer installed,
    directory creatable); return it as a Path.

    Raises
    ------
    ConfigError
        Unknown suffix (naming the known ones), ``.mf4`` without asammdf, or a directory
        that cannot be made.

    Examples
    --------
    >>> check_log_path("runs/bus.blf").suffix
    '.blf'
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        known = ", ".join(f"{s} ({name})" for s, name in FORMATS.items())
        raise ConfigError(f"--log {path}: unknown recording format {path.suffix or '(none)'!r}; "
                          f"use one of {known}")
    if suffix == ".mf4" and importlib.util.find_spec("asammdf") is None:
        raise ConfigError(f"--log {path}: .mf4 needs asammdf: pip install 'pmsm-hil-bench[mf4]'")
    if path.is_dir():
        raise ConfigError(f"--log {path}: is a directory")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--log {path}: cannot create {path.parent}: {exc}") from exc
    return path


class Recording:
    """A python-can writer fed one frame at a time, stamped with simulated or wall time.

    Parameters
    ----------
    path : Path
        Output file; the suffix picks the writer (see :data:`FORMATS`).
    time_mode : LogTime
        Simulated or wall-clock timestamps.
    period : float
        Control period (s): the simulated time between two measurements.
    measurement_id : int
        CAN id of the Measurement frame (the simulated clock's tick).

    Examples
    --------
    >>> import tempfile, can
    >>> path = Path(tempfile.mkdtemp()) / "x.asc"
    >>> with Recording(path, time_mode=LogTime.SIM, period=1e-3, measurement_id=0x21) as rec:
    ...     rec.write(can.Message(arbitration_id=0x21, data=b"12345678", is_extended_id=False))
    ...     rec.write(can.Message(arbitration_id=0x21, data=b"12345678", is_extended_id=False))
    >>> [m.timestamp for m in can.LogReader(str(path))]
    [0.0, 0.001]
    """

    def __init__(self, path: str | Path, *, time_mode: LogTime, period: float,
                 measurement_id: int) -> None:
        self.path = check_log_path(path)
        self.time_mode = time_mode
        self.period = period
        self.measurement_id = measurement_id
        self.frames = 0
        self.error: Exception | None = None
        self._ticks = -1
        self._closed = False
        self._lock = threading.Lock()
        self._writer: can.io.generic.MessageWriter | can.Listener = can.Logger(str(self.path))

    @property
    def closed(self) -> bool:
        """True once :meth:`close` ran."""
        return self._closed

    def write(self, msg: can.Message) -> None:
        """Record one frame (after a write error or :meth:`close`, frames are dropped)."""
        with self._lock:
            if self._closed or self.error is not None:
                return
            if msg.arbitration_id == self.measurement_id and not msg.is_error_frame:
                self._ticks += 1
            if self.time_mode is LogTime.SIM:
                stamp = max(self._ticks, 0) * self.period
            else:
                stamp = msg.timestamp if msg.timestamp > 0 else time.time()
            rec = can.Message(
                timestamp=stamp, arbitration_id=msg.arbitration_id,
                is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                is_error_frame=msg.is_error_frame, channel=msg.channel, dlc=msg.dlc,
                data=bytes(msg.data), is_fd=msg.is_fd, is_rx=msg.is_rx,
                bitrate_switch=msg.bitrate_switch,
                error_state_indicator=msg.error_state_indicator, check=False)
            try:
                self._writer.on_message_received(rec)
            except Exception as exc:
                self.error = exc
                logger.error("recording %s failed after %d frames: %s", self.path, self.frames,
                             exc)
                return
            self.frames += 1

    def close(self) -> None:
        """Finalise the file (BLF/MF4 write their index here); safe to call again."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.stop()
            except Exception as exc:
                self.error = self.error or exc
                logger.error("recording %s could not be finalised: %s", self.path, exc)

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
