"""Frequency response of the bench's loops: stimuli (:mod:`hil.stimuli.stimulus`), their
place in a config (:mod:`hil.stimuli.apply`), H1 and coherence
(:mod:`hil.response.estimate`), bandwidth and margins (:mod:`hil.response.margins`), the
amplitude limits (:mod:`hil.response.limits`) and a measurement (:mod:`hil.response.measure`).
"""
