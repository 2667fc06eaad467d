"""The CAN link: DBC codec, E2E protection, receiving checks, bus factory, hub, wire time.

Modules (import them directly; this package imports nothing heavy itself):

- :mod:`hil.link.codec` -- :class:`~hil.link.codec.Codec`, dataclasses <-> frames
- :mod:`hil.link.frames` -- decoded frame dataclasses and enums
- :mod:`hil.link.e2e` -- AUTOSAR E2E profiles 5 and 2
- :mod:`hil.link.sequence` -- :class:`~hil.link.sequence.SequenceChecker`
- :mod:`hil.link.receiver` -- :class:`~hil.link.receiver.FrameReceiver`, counts bad frames
- :mod:`hil.link.bus` -- :func:`~hil.link.bus.open_bus`, ``auto`` resolution
- :mod:`hil.link.hub` -- :class:`~hil.link.hub.EmbeddedHub`
- :mod:`hil.link.wire` -- wire time and bus load
- :mod:`hil.link.budget` -- the ``hil check`` verdict
- :mod:`hil.link.errors` -- the ``FrameError`` family
"""
