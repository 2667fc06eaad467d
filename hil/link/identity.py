"""What the bench's embedded hub calls itself, so the arming check can recognise it.

The hub's server-side bus (:class:`hil.link.hub_server.HubBus`) reports a ``channel_info``
that starts with :data:`HUB_IDENTITY`; :func:`hil.link.bus.require_armed` reads it back
after connecting. One constant, below both, so neither module imports the other.
"""

from __future__ import annotations

HUB_IDENTITY = "hil embedded hub"
"""Start of the ``channel_info`` the embedded hub's server-side bus reports."""
