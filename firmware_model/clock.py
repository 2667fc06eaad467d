"""The firmware's only clock use: an optional busy-wait to emulate a slow controller.

``FirmwareConfig.extra_compute_delay > 0`` makes each step spin this long on
``time.perf_counter`` (to test deadline-miss detection). Nothing else in
``firmware_model`` reads a clock.
"""

from __future__ import annotations

import time


def busy_wait(duration: float) -> None:
    """Spin on ``time.perf_counter`` for ``duration`` s (no sleep, no yield)."""
    end = time.perf_counter() + duration
    while time.perf_counter() < end:
        pass
