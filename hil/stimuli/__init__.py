"""Frequency-response stimuli as data: the signals (:mod:`hil.stimuli.stimulus`), their place in a
config (:mod:`hil.stimuli.apply`) and the analytic loop models a measurement is held against
(:mod:`hil.stimuli.model`).

Pure and below :mod:`hil.config`, which parses ``[[scenario.stimuli]]`` with them; the
measurement itself (runs, H1, margins) is :mod:`hil.response`, above the runtime.
"""
