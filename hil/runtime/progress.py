"""How a long run reports its progress: one callback type and how often it is called."""

from __future__ import annotations

from collections.abc import Callable

ProgressCallback = Callable[[int, int], None]
"""Called as ``progress(done_steps, total_steps)`` every few hundred steps."""

PROGRESS_EVERY = 500
"""Control steps between two progress calls."""
