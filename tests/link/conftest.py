"""Hypothesis without per-example deadlines: CI machines are shared and load spikes are not
codec bugs (the property checks stay exactly as strict)."""

from __future__ import annotations

from hypothesis import settings

settings.register_profile("bench", deadline=None)
settings.load_profile("bench")
