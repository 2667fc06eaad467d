"""Replay a recording: through the firmware model (exact check) or onto a bus.

:func:`read_recording` reads any format python-can's ``LogReader`` knows (by the file's
extension: ``.asc .blf .csv .db .log .mf4 .trc``). :func:`replay` feeds the recorded
measurement and bench frames to the firmware model and checks it produces exactly the
recorded gate vectors / duty codes; :func:`play_to_bus` sends the recorded frames at
their recorded timing.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import can

from hil.errors import ConfigError
from hil.inputs import require_regular
from hil.link.bus import make_message
from hil.runtime.conformance import ConformanceModel
from hil.runtime.manifest import check_e2e_key_fits

if TYPE_CHECKING:
    from collections.abc import Callable, Iterable, Iterator
    from pathlib import Path

    from hil.config import BenchConfig
    from hil.link.codec import Codec
    from hil.runtime.conformance import Comparison

logger = logging.getLogger(__name__)


def read_recording(path: str | Path) -> Iterator[can.Message]:
    """The frames of a recording, in order (data frames only: error/remote frames skipped).

    Raises
    ------
    ConfigError
        Missing or unreadable file, a format python-can cannot read, or no frame in it
        (raised lazily, while iterating, for errors inside the file).
    """
    p = require_regular(path, "recording")  # streamed below: no size cap
    try:
        reader = can.LogReader(str(p))
    except Exception as exc:  # python-can raises ValueError, OSError, parser errors...
        raise ConfigError(f"{p}: cannot read recording: {exc}") from exc
    return _frames(p, reader)


def _frames(path: Path, reader: Iterable[can.Message]) -> Iterator[can.Message]:
    count = 0
    try:
        for msg in reader:
            if msg.is_error_frame or msg.is_remote_frame:
                continue
            count += 1
            yield msg
    except ConfigError:
        raise
    except Exception as exc:  # a truncated or malformed file, whatever the parser raises
        raise ConfigError(f"{path}: unreadable recording after {count} frames: {exc}") from exc
    finally:
        stop = getattr(reader, "stop", None)
        if stop is not None:
            stop()
    if count == 0:
        raise ConfigError(f"{path}: the recording holds no CAN frames")


@dataclass(frozen=True, slots=True, kw_only=True)
class ReplayResult:
    """What a replay through the model found.

    ``compared`` command frames matched the model's decision until ``divergence`` (the
    first that did not, or None); ``missing`` measurements got no recorded command,
    ``unmatched`` commands answered no measurement the model handled.
    """

    frames: int
    measurements: int
    compared: int
    missing: int
    unmatched: int
    stopped_by: str
    divergence: Comparison | None

    @property
    def exact(self) -> bool:
        """Every recorded command was reproduced and none was left unmatched."""
        return self.divergence is None and self.unmatched == 0 and self.compared > 0


def replay(config: BenchConfig, frames: Iterable[can.Message], codec: Codec, *,
           source: object = "the recording") -> ReplayResult:
    """Feed the recorded frames to the firmware model of ``config``; stop at the first
    command it does not reproduce exactly (or at BenchControl STOP).

    Raises
    ------
    ConfigError
        Every E2E-protected frame of ``source`` failed its check (the codec's key is not
        the run's, :func:`~hil.runtime.manifest.check_e2e_key_fits`).
    """
    model = ConformanceModel(config.firmware, codec)
    compared = 0
    divergence = None
    for msg in frames:
        if msg.is_extended_id:
            model.frames += 1
            continue
        result = model.handle(msg.arbitration_id, msg.data, msg.timestamp)
        if result is not None:
            if not result.equal:
                divergence = result
                break
            compared += 1
        if model.stopped_by:
            break
    check_e2e_key_fits(source, model.receiver.stats, codec)
    pending = 1 if model.pending_command is not None and divergence is None else 0
    return ReplayResult(frames=model.frames, measurements=model.steps, compared=compared,
                        missing=model.missing + pending, unmatched=model.unmatched,
                        stopped_by=model.stopped_by, divergence=divergence)


def play_to_bus(
    frames: Iterable[can.Message],
    bus: can.BusABC,
    *,
    fd: bool = False,
    on_sent: Callable[[int], None] | None = None,
) -> int:
    """Send every frame at its recorded timing (gaps above 60 s cut); return how many.

    Timing follows :class:`can.MessageSync`: the first frame goes at once, each later
    one when its recorded offset from the first has passed.
    """
    sent = 0
    for msg in can.MessageSync(frames, timestamps=True, skip=60.0):
        bus.send(make_message(msg.arbitration_id, bytes(msg.data),
                              fd=fd or bool(msg.is_fd)))
        sent += 1
        if on_sent is not None:
            on_sent(sent)
    return sent
