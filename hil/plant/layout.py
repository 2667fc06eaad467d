"""Flat state of the plant: the layout its compiled kernels work on.

The plant keeps its parameters and state in two flat buffers (see
:mod:`firmware_model.jit`), floats ``f`` and ints ``n``, indexed by the offsets below,
plus two growing tables: the true-state samples (``SAMPLE_WIDTH`` floats per sample)
and the per-step rows of the emulator (``ROW_WIDTH`` floats per row).

==============  ===================================================================
float offset    meaning
==============  ===================================================================
``R_S`` ..      motor: r_s, l_d, l_q, psi_p, p, J, B (SI)
``H_MAX``       largest RK4 sub-step, s
``SAMPLE_DT``   grid of the true-state samples, s
``T`` ..        state: t (s), i_d, i_q (A), omega (rad/s), theta (rad, multi-turn)
``T_LOAD0``     load torque from t = 0, N*m
``U_DC``        DC-link voltage, V
``PERIOD``      control period, s
``LSB``         A per ADC code
``SIGMA``       current-sensor noise, A
``I_TRIP``      hardware over-current trip, A (peak phase current; inf = off)
``OMEGA_TRIP``  over-speed trip, rad/s (inf = off)
``PAIR_I``      two-phase conduction: current of the first conducting phase, A
``TRIP_T``      time of the first latch, s (nan before)
``FI_GAIN``     sensor faults (:mod:`hil.plant.faults`): gain of the i_a, i_b sensors (1)
``FI_OFFSET``   offset of the i_a, i_b sensors, A
``FI_NOISE``    extra noise sample of the i_a, i_b sensors this step, A
``FI_STUCK``    stuck reading of the i_a, i_b sensors, A (nan = not stuck)
``T_EXTRA``     extra load torque (``load_impulse``), N*m
``DC_C`` ..     DC-link model (:mod:`hil.plant.dc_link`): capacitance F, source
                resistance ohm, over-voltage trip V, chopper threshold V, chopper
                resistance ohm (inf = off), supply voltage V (``dc_link_sag`` lowers it)
``SERIES``      scratch of the interval solution (:mod:`hil.plant.interval`): the power
                series' coefficients of i_d, i_q, omega, theta, cos and sin of the
                electrical angle, ``SERIES_ORDER + 1`` each
``ANGLE``       the angle cache (:func:`hil.plant.pmsm.angle_cos_sin`): theta (rad, mech)
                and cos, sin of its electrical angle, NaN = none
``EXP``         the closed form's constants (:mod:`hil.plant.exponential`): r_s / L times
                the sample step, and e^-x, -expm1(-x) of it (0 = none yet)
``LOAD``        load profile, ``(time s, torque N*m, slope N*m/s)`` triples
                (``LoadProfile.breakpoints``), ``n[N_LOADS]`` of them; then the sensor
                noise buffer from ``n[NOISE_OFF]``
==============  ===================================================================

================  ======================================================================
int offset        meaning
================  ======================================================================
``SAMPLES``       samples recorded (the next one is due at ``SAMPLES * sample_dt``)
``N_LOADS``       number of load breakpoints
``K``             control periods simulated
``LEGS``          switching state the inverter holds
``LEG_TRANS``     leg transitions so far
``PEND``          pending command (delay 1): vector, duty codes a, b, c
``DELAY``         actuation delay, 0 or 1
``PWM``           1: commands are duty codes (FOC), 0: gate vectors
``NOISE_OFF``     first noise value in ``f``; ``NOISE_POS`` next unused; ``NOISE_END`` end
``CODE_MIN``      smallest / largest ADC code, encoder counts per revolution
``MEAS``          last measurement: i_a code, i_b code, encoder count
``ROWS``          emulator rows written
``LATCH``         latched causes (:class:`~hil.plant.params.LatchCause` bits), 0 = none
``SAFE_MODE``     what a latch applies: 0 = active short circuit (000), 1 = freewheel
``TOPO``          conduction: 3 = three phases, 0/1/2 = that phase open (two-phase
                  series circuit), -1 = no current (see :mod:`hil.plant.stage`)
``DIR``           current direction of each leg whose diodes conduct (+1 in, -1 out, 0)
``LEG_FAULT``     per leg: 0 = as commanded, else 1 + forced leg mode (stage.LEG_*)
``PEND_EN``       pending enable (delay 1)
``TRIP_K``        step in which the first latch happened (-1 before)
``SAFE_NOW``      1: this step applies the safe state without latching (missed command)
``STAGE``         leg modes applied last (4*m_a + ... packed base 4; diagnostics)
``ROW_BASE``      rows drained out of the row table (table row = ``ROWS - ROW_BASE``)
``SAMPLE_BASE``   samples drained out of the sample table (likewise)
``SENSOR_FAULT``  1: a current-sensor fault is active (``FI_*`` apply)
``ENC_FAULT``     0 none, 1 offset (``ENC_OFFSET`` counts), 2 frozen at ``ENC_OFFSET``
``STALL``         1: rotor locked (omega = 0)
``DCL``           1: the DC-link model is on (``U_DC`` is its state), 0: ideal source
``DC_RECT``       1: the supply only sources current (diode front end)
``DC_CHOP``       1: the brake chopper conducted over the last period
``LOAD_RAMPS``    1: the load profile has ramps (the load is evaluated per sub-step)
``REARM``         1: the bench enabled the drive; the next applied command with enable = 1
                  releases a latch whose only cause is a disable (``LatchCause.DISABLE``)
``INTEGRATOR``    1: intervals take the interval solution where it applies, 0: RK4 always
``N_CLOSED``      intervals solved by the interval solution (``plant_intervals``)
``N_INTEG``       intervals integrated by RK4 (``advance_rk4`` or the power stage's)
================  ======================================================================

Row columns (:class:`~hil.plant.emulator.PlantLog` fields in order): t, theta, omega,
i_d, i_q, t_load, i_a_meas, i_b_meas, encoder, vector, duty_a, duty_b, duty_c, latch,
i_a, i_b, i_c, u_dc.
Sample columns (:class:`~hil.plant.pmsm.SampleLog`): t, i_d, i_q, omega, theta, t_load.
"""

from __future__ import annotations

R_S, L_D, L_Q, PSI_P, POLES, J_ROTOR, B_VISC, H_MAX, SAMPLE_DT = 0, 1, 2, 3, 4, 5, 6, 7, 8
T, I_D, I_Q, OMEGA, THETA = 9, 10, 11, 12, 13
T_LOAD0, U_DC, PERIOD, LSB, SIGMA = 14, 15, 16, 17, 18
I_TRIP, OMEGA_TRIP, PAIR_I, TRIP_T = 19, 20, 21, 22
FI_GAIN, FI_OFFSET, FI_NOISE, FI_STUCK = 23, 25, 27, 29
T_EXTRA = 31
DC_C, DC_RS, DC_UTRIP, DC_UCH, DC_RCH, DC_SRC = 32, 33, 34, 35, 36, 37
SERIES_ORDER = 24
SERIES = 38
ANGLE = SERIES + 6 * (SERIES_ORDER + 1)
EXP = ANGLE + 3
LOAD = EXP + 3

SAMPLES, N_LOADS, K, LEGS, LEG_TRANS = 0, 1, 2, 3, 4
PEND = 5
DELAY, PWM, NOISE_OFF, NOISE_POS, NOISE_END = 9, 10, 11, 12, 13
CODE_MIN, CODE_MAX, ENC_COUNTS = 14, 15, 16
MEAS = 17
ROWS = 20
LATCH, SAFE_MODE, TOPO = 21, 22, 23
DIR = 24
LEG_FAULT = 27
PEND_EN, TRIP_K, SAFE_NOW, STAGE = 30, 31, 32, 33
ROW_BASE, SAMPLE_BASE = 34, 35
SENSOR_FAULT, ENC_FAULT, ENC_OFFSET, STALL = 36, 37, 38, 39
DCL, DC_RECT, DC_CHOP, LOAD_RAMPS = 40, 41, 42, 43
REARM = 44
INTEGRATOR, N_CLOSED, N_INTEG = 45, 46, 47
INT_SIZE = 48

SAMPLE_WIDTH = 6
ROW_WIDTH = 18
ROW_FIELDS = ("t", "theta", "omega", "i_d", "i_q", "t_load", "i_a_meas", "i_b_meas",
              "encoder", "vector", "duty_a", "duty_b", "duty_c", "latch", "i_a", "i_b", "i_c",
              "u_dc")
SAMPLE_FIELDS = ("t", "i_d", "i_q", "omega", "theta", "t_load")
