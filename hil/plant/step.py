"""The plant's control period as compiled kernels: the command in, the legs, the DC
link, the row log and the sensors out.

:func:`emulator_step` is the body of :meth:`hil.plant.emulator.PlantEmulator.step` (and the
offline loop calls it directly on the emulator's buffers).

Timing (docs/design/spec.md §3): measurement k is sampled at t_k = k * control_period. With
``actuation_delay_steps = 0`` the command answering measurement k acts over
[t_k, t_{k+1}]; with 1 it acts over [t_{k+1}, t_{k+2}] (vector 0 / 50 % duties
before the first command).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from firmware_model.jit import kernel
from firmware_model.signals import DUTY_CODE_MAX
from hil.plant import layout as lay
from hil.plant.circuit import LEG_HIGH, LEG_LOW, LEG_OFF, TOPO_THREE, phase_currents
from hil.plant.dc_link import dc_link_update
from hil.plant.interval import advance
from hil.plant.inverter import (
    SQRT3,
    commutations,
    pwm_edges,
    pwm_times,
    segment_vector,
    state_voltage,
)
from hil.plant.params import LatchCause
from hil.plant.pmsm import angle_cos_sin, latch, load_at
from hil.plant.sensors import adc_code, encoder_count
from hil.plant.stage import advance_stage

if TYPE_CHECKING:
    from firmware_model.jit import FloatBuffer, IntBuffer

_EPS_T = 1e-12
ENABLED, DISABLE, SAFE_TICK = 1, 0, 2
"""``enable`` argument of :func:`emulator_step`: the command enables the stage; it asks for
the safe state (latched); this one step applies the safe state without latching."""
DISABLE_CAUSE = int(LatchCause.DISABLE)
OVER_VOLTAGE_CAUSE = int(LatchCause.OVER_VOLTAGE)


@kernel
def measure(f: FloatBuffer, n: IntBuffer) -> tuple[int, int, int]:
    """Sample the sensors at the current state; stores and returns the three codes."""
    th = f[lay.THETA]
    i_d = f[lay.I_D]
    i_q = f[lay.I_Q]
    c, s = angle_cos_sin(f, th)
    i_alpha = i_d * c - i_q * s
    i_beta = i_d * s + i_q * c
    i_a = i_alpha
    i_b = -0.5 * i_alpha + 0.5 * SQRT3 * i_beta
    if n[lay.SENSOR_FAULT] != 0:  # hil.plant.faults: the sensor sees gain * i + offset
        i_a = f[lay.FI_GAIN] * i_a + f[lay.FI_OFFSET] + f[lay.FI_NOISE]
        i_b = f[lay.FI_GAIN + 1] * i_b + f[lay.FI_OFFSET + 1] + f[lay.FI_NOISE + 1]
    sigma = f[lay.SIGMA]
    if sigma > 0.0:
        pos = n[lay.NOISE_POS]
        i_a += sigma * f[pos]
        i_b += sigma * f[pos + 1]
        n[lay.NOISE_POS] = pos + 2
    if n[lay.SENSOR_FAULT] != 0:
        if not math.isnan(f[lay.FI_STUCK]):
            i_a = f[lay.FI_STUCK]
        if not math.isnan(f[lay.FI_STUCK + 1]):
            i_b = f[lay.FI_STUCK + 1]
    lsb = f[lay.LSB]
    code_a = adc_code(i_a, lsb, n[lay.CODE_MIN], n[lay.CODE_MAX])
    code_b = adc_code(i_b, lsb, n[lay.CODE_MIN], n[lay.CODE_MAX])
    enc = encoder_count(th, n[lay.ENC_COUNTS])
    if n[lay.ENC_FAULT] == 1:  # a jump (glitch) or noise of ENC_OFFSET counts
        enc = (enc + n[lay.ENC_OFFSET]) % n[lay.ENC_COUNTS]
    elif n[lay.ENC_FAULT] == 2:  # frozen at ENC_OFFSET
        enc = n[lay.ENC_OFFSET]
    n[lay.MEAS] = code_a
    n[lay.MEAS + 1] = code_b
    n[lay.MEAS + 2] = enc
    return code_a, code_b, enc


@kernel
def log_row(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, n: IntBuffer, rows: FloatBuffer, vector: int, duty_a: int, duty_b: int,
    duty_c: int,
) -> None:
    """Append the row of step k: state at t_k, measurement k, the command applied."""
    j = (n[lay.ROWS] - n[lay.ROW_BASE]) * lay.ROW_WIDTH
    t = f[lay.T]
    rows[j] = t
    rows[j + 1] = f[lay.THETA]
    rows[j + 2] = f[lay.OMEGA]
    rows[j + 3] = f[lay.I_D]
    rows[j + 4] = f[lay.I_Q]
    rows[j + 5] = load_at(f, n, t)
    lsb = f[lay.LSB]
    rows[j + 6] = n[lay.MEAS] * lsb
    rows[j + 7] = n[lay.MEAS + 1] * lsb
    rows[j + 8] = n[lay.MEAS + 2]
    if n[lay.PWM] == 0:
        rows[j + 9] = vector
        rows[j + 10] = math.nan
        rows[j + 11] = math.nan
        rows[j + 12] = math.nan
    else:
        rows[j + 9] = -1
        rows[j + 10] = duty_a / DUTY_CODE_MAX
        rows[j + 11] = duty_b / DUTY_CODE_MAX
        rows[j + 12] = duty_c / DUTY_CODE_MAX
    rows[j + 13] = n[lay.LATCH]
    i_a, i_b, i_c = phase_currents(f, n)
    rows[j + 14] = i_a
    rows[j + 15] = i_b
    rows[j + 16] = i_c
    rows[j + 17] = f[lay.U_DC]
    n[lay.ROWS] += 1


@kernel
def leg_modes(n: IntBuffer, vector: int) -> tuple[int, int, int]:
    """Leg modes (``stage.LEG_*``) over a segment commanded ``vector``: the command, or the
    safe state once latched (or for a safe tick), then the leg faults on top."""
    m_a, m_b, m_c = (vector >> 2) & 1, (vector >> 1) & 1, vector & 1
    if n[lay.LATCH] != 0 or n[lay.SAFE_NOW] != 0:
        safe = LEG_OFF if n[lay.SAFE_MODE] == 1 else LEG_LOW
        m_a, m_b, m_c = safe, safe, safe
    fa, fb, fc = n[lay.LEG_FAULT], n[lay.LEG_FAULT + 1], n[lay.LEG_FAULT + 2]
    if fa != 0:
        m_a = fa - 1
    if fb != 0:
        m_b = fb - 1
    if fc != 0:
        m_c = fc - 1
    return m_a, m_b, m_c


@kernel
def leg_dc(mode: int, i: float) -> float:
    """DC-link current (A, drawn from the link) of one leg in ``mode`` carrying phase
    current ``i`` (into the motor): the upper switch passes it, the upper diode of a leg
    that is off only while it flows out of the motor, a lower switch or an open leg none."""
    if mode == LEG_HIGH:
        return i
    if mode == LEG_OFF:
        return min(i, 0.0)
    return 0.0


@kernel
def dc_current(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, n: IntBuffer, vector: int, duty_a: int, duty_b: int, duty_c: int,
) -> float:
    """The inverter's DC current now (A, drawn from the link) under the step's command
    (``hil.plant.dc_link``): per leg its mode (the command, the safe state, a leg fault),
    a PWM leg its duty times its phase current."""
    i_a, i_b, i_c = phase_currents(f, n)
    m_a, m_b, m_c = leg_modes(n, vector)
    if n[lay.PWM] == 0 or n[lay.LATCH] != 0 or n[lay.SAFE_NOW] != 0:
        return leg_dc(m_a, i_a) + leg_dc(m_b, i_b) + leg_dc(m_c, i_c)
    total = 0.0
    duties = (duty_a, duty_b, duty_c)
    currents = (i_a, i_b, i_c)
    modes = (m_a, m_b, m_c)
    for x in range(3):
        if n[lay.LEG_FAULT + x] != 0:
            total += leg_dc(modes[x], currents[x])
        else:
            total += duties[x] / DUTY_CODE_MAX * currents[x]
    return total


@kernel
def step_dc_link(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, n: IntBuffer, i_dc0: float, vector: int, duty_a: int, duty_b: int,
    duty_c: int, t1: float,
) -> None:
    """Advance the DC-link model over the period that just ended (mean DC current: the
    trapezoid of its two ends) and latch the over-voltage trip at ``t1`` if reached."""
    i_dc1 = dc_current(f, n, vector, duty_a, duty_b, duty_c)
    u, chop = dc_link_update(f[lay.U_DC], 0.5 * (i_dc0 + i_dc1), f[lay.PERIOD],
                             f[lay.DC_SRC], f[lay.DC_C], f[lay.DC_RS], n[lay.DC_RECT],
                             f[lay.DC_UCH], f[lay.DC_RCH])
    f[lay.U_DC] = u
    n[lay.DC_CHOP] = chop
    if u >= f[lay.DC_UTRIP] and n[lay.LATCH] & OVER_VOLTAGE_CAUSE == 0:
        latch(f, n, OVER_VOLTAGE_CAUSE, t1)


@kernel
def apply_vector(
    f: FloatBuffer, n: IntBuffer, samples: FloatBuffer, vector: int, t_end: float
) -> None:
    """Advance to ``t_end`` (s) with ``vector`` commanded: switched legs through
    :func:`~hil.plant.interval.advance`, any leg off or open through
    :func:`~hil.plant.stage.advance_stage`; a trip inside switches to the safe state for
    the rest of the segment."""
    while True:
        before = n[lay.LATCH]
        m_a, m_b, m_c = leg_modes(n, vector)
        if m_a <= 1 and m_b <= 1 and m_c <= 1 and n[lay.STALL] == 0:
            n[lay.TOPO] = TOPO_THREE
            u_alpha, u_beta = state_voltage(4 * m_a + 2 * m_b + m_c, f[lay.U_DC])
            advance(f, n, samples, u_alpha, u_beta, t_end)
        else:
            advance_stage(f, n, samples, m_a, m_b, m_c, t_end)
        if n[lay.LATCH] == before or f[lay.T] >= t_end - _EPS_T:
            break


@kernel
def emulator_step(  # noqa: PLR0917  (positional kernel)
    f: FloatBuffer, n: IntBuffer, samples: FloatBuffer, rows: FloatBuffer,
    vector: int, duty_a: int, duty_b: int, duty_c: int, enable: int,
) -> tuple[int, int, int]:
    """One control period of :class:`PlantEmulator` (the body of its ``step``).

    Takes the command answering the latest measurement (a vector, or three duty codes
    when ``n[PWM]``, and ``enable``: :data:`ENABLED`, :data:`DISABLE` = latch the safe
    state, :data:`SAFE_TICK` = the safe state for this step only), logs the row, advances
    one period, measures; returns the codes.
    """
    if n[lay.DELAY] != 0:
        pv, pa, pb, pc = n[lay.PEND], n[lay.PEND + 1], n[lay.PEND + 2], n[lay.PEND + 3]
        pe = n[lay.PEND_EN]
        n[lay.PEND] = vector
        n[lay.PEND + 1] = duty_a
        n[lay.PEND + 2] = duty_b
        n[lay.PEND + 3] = duty_c
        n[lay.PEND_EN] = enable
        vector, duty_a, duty_b, duty_c, enable = pv, pa, pb, pc, pe
    k = n[lay.K]
    period = f[lay.PERIOD]
    t0 = k * period
    t1 = (k + 1) * period
    if enable == DISABLE:
        latch(f, n, DISABLE_CAUSE, t0)
    elif enable == ENABLED and n[lay.REARM] != 0:
        n[lay.REARM] = 0
        if n[lay.LATCH] == DISABLE_CAUSE:  # the drive was disabled, nothing tripped, and the
            n[lay.LATCH] = 0               # bench enabled it again (CiA 402 enable operation)
            n[lay.TRIP_K] = -1
            f[lay.TRIP_T] = math.nan
    n[lay.SAFE_NOW] = 1 if enable == SAFE_TICK else 0
    log_row(f, n, rows, vector, duty_a, duty_b, duty_c)
    u_dc = f[lay.U_DC]
    dc_link = n[lay.DCL] != 0
    i_dc0 = dc_current(f, n, vector, duty_a, duty_b, duty_c) if dc_link else 0.0
    plain = (n[lay.LATCH] == 0 and n[lay.SAFE_NOW] == 0 and n[lay.LEG_FAULT] == 0
             and n[lay.LEG_FAULT + 1] == 0 and n[lay.LEG_FAULT + 2] == 0
             and n[lay.STALL] == 0)
    if not plain and (n[lay.LATCH] != 0 or n[lay.SAFE_NOW] != 0):
        # the safe state over the whole period: the gate commands do not reach the legs
        if n[lay.SAFE_MODE] == 0:
            n[lay.LEG_TRANS] += commutations(n[lay.LEGS], 0)
        n[lay.LEGS] = 0
        apply_vector(f, n, samples, 0, t1)
    elif n[lay.PWM] == 0:
        n[lay.LEG_TRANS] += commutations(n[lay.LEGS], vector)
        n[lay.LEGS] = vector
        if plain:
            n[lay.TOPO] = TOPO_THREE
            u_alpha, u_beta = state_voltage(vector, u_dc)
            advance(f, n, samples, u_alpha, u_beta, t1)
            if n[lay.LATCH] != 0 and f[lay.T] < t1 - _EPS_T:  # tripped inside the period
                apply_vector(f, n, samples, 0, t1)
        else:
            apply_vector(f, n, samples, vector, t1)
    else:
        edges = pwm_edges(duty_a / DUTY_CODE_MAX, duty_b / DUTY_CODE_MAX,
                          duty_c / DUTY_CODE_MAX, period)
        times = pwm_times(edges, period)
        last = 0
        for i in range(7):
            if times[i + 1] - times[i] > 0.0:
                last = i
        t = t0
        for i in range(7):
            start = times[i]
            end = times[i + 1]
            if end - start <= 0.0:
                continue
            seg = segment_vector(edges, 0.5 * (start + end))
            t = t1 if i == last else t + (end - start)
            if n[lay.LATCH] != 0:  # tripped in an earlier segment: safe to the period's end
                apply_vector(f, n, samples, 0, t1)
                break
            n[lay.LEG_TRANS] += commutations(n[lay.LEGS], seg)
            n[lay.LEGS] = seg
            if plain:
                n[lay.TOPO] = TOPO_THREE
                u_alpha, u_beta = state_voltage(seg, u_dc)
                advance(f, n, samples, u_alpha, u_beta, t)
                if n[lay.LATCH] != 0 and f[lay.T] < t - _EPS_T:
                    apply_vector(f, n, samples, 0, t1)
                    break
            else:
                apply_vector(f, n, samples, seg, t)
    if dc_link:
        step_dc_link(f, n, i_dc0, vector, duty_a, duty_b, duty_c, t1)
    n[lay.K] = k + 1
    return measure(f, n)
