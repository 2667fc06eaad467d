"""Physical faults on a schedule: sensors, power stage, mechanics (pure: numpy + stdlib).

:class:`PlantFaults` drives a :class:`~hil.plant.emulator.PlantEmulator` from the
schedule's physical entries, before and after each control step:

* **power stage** (before the step, over the whole period): ``open_phase`` disconnects a
  leg (``LEG_OPEN``: its current exactly zero, the other two in series, see
  :mod:`hil.plant.stage`); ``gate_stuck`` forces a leg's upper (``level = "high"``) or
  lower switch on whatever the command; ``dc_link_sag`` sets the DC-link voltage to
  ``u_dc`` (linearly from the nominal value over ``ramp_s``), restored after the window.
* **sensors** (after the step, on the measurement the step returns, sampled at its end):
  ``current_offset`` / ``current_gain`` / ``current_noise`` / ``current_stuck`` on the ADC
  code of phase a or b (re-quantised and clipped to the ADC's range, as the converter
  would), ``encoder_glitch`` (a jump of ``counts``), ``encoder_freeze``,
  ``encoder_noise`` on the encoder count (wrapped per revolution). The faulted codes are
  written back as the plant's measurement, so the row of the next step logs what the
  firmware received (``i_a_meas``, ``i_b_meas``, ``encoder``) while the true currents stay
  untouched.
* **mechanics**: ``load_impulse`` adds ``torque`` to the load profile over its window
  (:func:`with_load_impulses`, applied when the plant is built: exact load steps).

Noise draws come from a generator seeded by ``(seed, schedule index)``: a lockstep run and
its offline twin see the same values.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from firmware_model.signals import Measurement
from hil.faults.schedule import FaultKind
from hil.plant import layout as lay
from hil.plant.stage import LEG_HIGH, LEG_LOW, LEG_OPEN

if TYPE_CHECKING:
    from hil.faults.schedule import FaultEntry, FaultSchedule
    from hil.plant.emulator import PlantEmulator
    from hil.plant.params import LoadProfile

AVAILABLE: frozenset[FaultKind] = frozenset({
    FaultKind.CURRENT_OFFSET, FaultKind.CURRENT_GAIN, FaultKind.CURRENT_NOISE,
    FaultKind.CURRENT_STUCK, FaultKind.ENCODER_GLITCH, FaultKind.ENCODER_FREEZE,
    FaultKind.ENCODER_NOISE, FaultKind.OPEN_PHASE, FaultKind.GATE_STUCK,
    FaultKind.DC_LINK_SAG, FaultKind.LOAD_IMPULSE,
})
"""Physical kinds this plant injects (``stall`` is not modelled yet)."""

_PHASE = {"a": 0, "b": 1, "c": 2}
_STAGE = (FaultKind.OPEN_PHASE, FaultKind.GATE_STUCK, FaultKind.DC_LINK_SAG)
_SENSOR = (FaultKind.CURRENT_OFFSET, FaultKind.CURRENT_GAIN, FaultKind.CURRENT_NOISE,
           FaultKind.CURRENT_STUCK, FaultKind.ENCODER_GLITCH, FaultKind.ENCODER_FREEZE,
           FaultKind.ENCODER_NOISE)


def with_load_impulses(load: LoadProfile, schedule: FaultSchedule,
                       duration: float) -> LoadProfile:
    """``load`` with every ``load_impulse`` of ``schedule`` added over its window."""
    impulses = [e for e in schedule.entries if e.kind is FaultKind.LOAD_IMPULSE]
    if not impulses:
        return load
    times = sorted({t for t, _ in load.steps}
                   | {e.start_s for e in impulses}
                   | {e.end_s for e in impulses if e.end_s <= duration})
    steps = tuple((t, load.at(t) + sum(e.param("torque") for e in impulses if e.active(t)))
                  for t in times)
    initial = load.t_load_initial + sum(e.param("torque") for e in impulses if e.active(0.0))
    return replace(load, t_load_initial=initial, steps=tuple(s for s in steps if s[0] > 0.0))


@dataclass(slots=True)
class _Active:
    index: int
    entry: FaultEntry
    rng: np.random.Generator | None = None
    frozen: int | None = None
    first_step: int = -1


@dataclass(slots=True)
class PlantFaults:
    """The schedule's physical faults on one plant emulator (see the module docstring).

    Parameters
    ----------
    schedule : FaultSchedule
        The run's schedule (only sensor and power-stage entries act here).
    period : float
        Control period, s.
    seed : int
        Scenario seed.
    u_dc : float
        Nominal DC-link voltage, V.

    Example
    -------
    >>> from hil.faults.schedule import FaultSchedule, parse_cli_fault
    >>> faults = PlantFaults.build(FaultSchedule((parse_cli_fault("encoder_glitch@0:counts=5"),)),
    ...                            period=25e-6, seed=1, u_dc=48.0)
    >>> bool(faults)
    True
    """

    period: float
    u_dc: float
    stage: list[_Active] = field(default_factory=list)
    sensor: list[_Active] = field(default_factory=list)
    first_step: dict[int, int] = field(default_factory=dict)

    @classmethod
    def build(cls, schedule: FaultSchedule, *, period: float, seed: int,
              u_dc: float) -> PlantFaults:
        """The driver of ``schedule``'s sensor and power-stage faults."""
        out = cls(period=period, u_dc=u_dc)
        for index, entry in enumerate(schedule.entries):
            rng = None
            if entry.kind in (FaultKind.CURRENT_NOISE, FaultKind.ENCODER_NOISE):
                rng = np.random.default_rng([seed & 0xFFFF_FFFF, index, 0x5E5])
            if entry.kind in _STAGE:
                out.stage.append(_Active(index, entry, rng))
            elif entry.kind in _SENSOR:
                out.sensor.append(_Active(index, entry, rng))
            elif entry.kind is FaultKind.LOAD_IMPULSE:
                out.first_step[index] = round(entry.start_s / period)
        return out

    def __bool__(self) -> bool:
        return bool(self.stage) or bool(self.sensor)

    def _hit(self, a: _Active, k: int) -> None:
        if a.first_step < 0:
            a.first_step = k
            self.first_step[a.index] = k

    def before_step(self, k: int, emulator: PlantEmulator) -> None:
        """Power-stage faults over control period ``k`` (from ``k * period``)."""
        if not self.stage:
            return
        t = k * self.period
        n, f = emulator.plant.n, emulator.plant.f
        legs = [0, 0, 0]
        u_dc = self.u_dc
        for a in self.stage:
            e = a.entry
            if not e.active(t):
                continue
            self._hit(a, k)
            if e.kind is FaultKind.OPEN_PHASE:
                legs[_PHASE[e.param("phase")]] = 1 + LEG_OPEN
            elif e.kind is FaultKind.GATE_STUCK:
                level = LEG_HIGH if e.param("level") == "high" else LEG_LOW
                legs[_PHASE[e.param("phase")]] = 1 + level
            else:
                ramp = e.param("ramp_s")
                frac = 1.0 if ramp <= 0.0 else min(1.0, (t - e.start_s) / ramp)
                u_dc = self.u_dc + (e.param("u_dc") - self.u_dc) * frac
        for i in range(3):
            n[lay.LEG_FAULT + i] = legs[i]
        f[lay.U_DC] = u_dc

    def after_step(self, k: int, emulator: PlantEmulator, meas: Measurement) -> Measurement:
        """Sensor faults on the measurement sampled at the end of period ``k - 1``
        (``k * period``; ``k = 0``: the first one); returns what the sensors report."""
        if not self.sensor:
            return meas
        t = k * self.period
        sensors = emulator.sensor_params
        lsb = sensors.adc_lsb
        lo, hi = sensors.adc_code_min, sensors.adc_code_max
        counts = sensors.encoder_counts
        codes = [meas.i_a_code, meas.i_b_code]
        enc = meas.encoder_count
        for a in self.sensor:
            e = a.entry
            if not e.active(t):
                a.frozen = None
                continue
            self._hit(a, k)
            kind = e.kind
            if kind in (FaultKind.ENCODER_GLITCH, FaultKind.ENCODER_FREEZE,
                        FaultKind.ENCODER_NOISE):
                if kind is FaultKind.ENCODER_GLITCH:
                    enc = (enc + e.param("counts")) % counts
                elif kind is FaultKind.ENCODER_FREEZE:
                    if a.frozen is None:
                        a.frozen = enc
                    enc = a.frozen
                else:
                    assert a.rng is not None
                    enc = (enc + round(float(a.rng.normal(0.0, e.param("std"))))) % counts
                continue
            i = _PHASE[e.param("phase")]
            code = codes[i]
            if kind is FaultKind.CURRENT_OFFSET:
                code = round(code + e.param("offset") / lsb)
            elif kind is FaultKind.CURRENT_GAIN:
                code = round(code * e.param("gain"))
            elif kind is FaultKind.CURRENT_NOISE:
                assert a.rng is not None
                code = round(code + float(a.rng.normal(0.0, e.param("std"))) / lsb)
            else:
                if a.frozen is None:
                    a.frozen = code
                code = a.frozen
            codes[i] = max(lo, min(hi, code))
        n = emulator.plant.n
        n[lay.MEAS], n[lay.MEAS + 1], n[lay.MEAS + 2] = codes[0], codes[1], enc
        return Measurement(meas.counter, codes[0], codes[1], enc)

    def report(self) -> dict[int, dict[str, Any]]:
        """Per schedule index: when the fault first acted (simulated s)."""
        return {index: {"injected_at_s": step * self.period,
                        "detected_by": "not detected", "reaction": "none"}
                for index, step in self.first_step.items() if step >= 0}
