"""Terminal dashboard of live bench states (rich).

:mod:`hil.dashboard.state` turns received frames into a :class:`DashboardSnapshot`,
:mod:`hil.dashboard.render` draws a snapshot (pure, ``render``), :mod:`hil.dashboard.app` runs the
live display (queue, render thread, keys). Nothing here is on the control path: frames
are handed over with :meth:`LiveDashboard.feed` (a queue put) and decoded in the
dashboard's own thread.
"""

from __future__ import annotations

from hil.dashboard.app import LiveDashboard
from hil.dashboard.snapshot import DashboardSnapshot
from hil.dashboard.state import DashboardState

__all__ = ["DashboardSnapshot", "DashboardState", "LiveDashboard"]
