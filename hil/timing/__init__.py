"""Timing of a bench run: wall-clock pacing, statistics and pass/fail checks."""
