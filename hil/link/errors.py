"""Errors of the CAN link layer: the ``FrameError`` family for bad received frames.

They extend :class:`hil.errors.TransportError` (exit code 3) so an unhandled one maps to
"bus, transport or peer failure". A receiving process normally does not let them out:
:class:`hil.link.receiver.FrameReceiver` counts them and drops the frame.
"""

from __future__ import annotations

from hil.errors import TransportError


class FrameError(TransportError):
    """A received frame that cannot be used.

    Parameters
    ----------
    message : str
        What is wrong, for humans.
    frame_id : int
        CAN identifier of the offending frame.
    """

    def __init__(self, message: str, frame_id: int) -> None:
        super().__init__(message)
        self.frame_id = frame_id


class UnknownIdError(FrameError):
    """The identifier is not in the DBC for this node id (or is another node's)."""


class DlcError(FrameError):
    """The payload length differs from the DBC message length."""


class CrcError(FrameError):
    """The AUTOSAR E2E CRC does not match the payload."""


class SignalValueError(FrameError):
    """A raw signal value outside its documented range (e.g. vector code 8..14)."""
