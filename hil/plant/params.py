"""Physical parameters of the emulated drive (SI units, gym-electric-motor names)."""

from __future__ import annotations

import enum
import itertools
import math
from dataclasses import dataclass


def _positive(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


@dataclass(frozen=True, slots=True, kw_only=True)
class PmsmParams:
    """Permanent-magnet synchronous motor with its mechanical load.

    ===========  ============  ==========================================
    field        unit          meaning
    ===========  ============  ==========================================
    ``r_s``      ohm           stator resistance
    ``l_d``      H             d-axis inductance
    ``l_q``      H             q-axis inductance
    ``psi_p``    Wb            permanent-magnet flux linkage
    ``p``        1             pole pairs
    ``j_rotor``  kg*m^2        total inertia of rotor and load
    ``b_visc``   N*m*s/rad     viscous friction coefficient
    ===========  ============  ==========================================

    Examples
    --------
    >>> m = PmsmParams(r_s=0.12, l_d=0.33e-3, l_q=0.33e-3, psi_p=0.07 / 7.5, p=5,
    ...                j_rotor=5.88e-4, b_visc=1e-4)
    >>> round(m.k_t, 6)
    0.07
    """

    r_s: float
    l_d: float
    l_q: float
    psi_p: float
    p: int
    j_rotor: float
    b_visc: float = 0.0

    def __post_init__(self) -> None:
        _positive(self, "r_s", "l_d", "l_q", "psi_p", "j_rotor")
        if self.p < 1:
            raise ValueError(f"p must be an integer >= 1, got {self.p!r}")
        if not (math.isfinite(self.b_visc) and self.b_visc >= 0.0):
            raise ValueError(f"b_visc must be finite and >= 0, got {self.b_visc!r}")

    @property
    def k_t(self) -> float:
        """Torque constant 1.5 * p * psi_p (N*m/A)."""
        return 1.5 * self.p * self.psi_p


@dataclass(frozen=True, slots=True, kw_only=True)
class InverterParams:
    """Two-level voltage-source inverter with ideal switches.

    ========  ====  =================
    ``u_dc``  V     DC-link voltage
    ========  ====  =================
    """

    u_dc: float

    def __post_init__(self) -> None:
        _positive(self, "u_dc")


@dataclass(frozen=True, slots=True, kw_only=True)
class DcLinkParams:
    """The optional DC-link model (``[dc_link]``): a capacitor fed by the supply
    (``InverterParams.u_dc``) through a source resistance, with an over-voltage trip and a
    brake chopper. Without it the link is an ideal source (``u_dc`` whatever flows).

    =================  ====  ==============================================================
    field              unit  meaning
    =================  ====  ==============================================================
    ``capacitance``    F     DC-link capacitance
    ``r_source``       ohm   resistance between the supply and the link
    ``rectifier``      -     True: the supply only sources current (a diode front end):
                             regenerated energy charges the capacitor; False: it also
                             sinks current (through ``r_source``)
    ``u_trip``         V     over-voltage trip: the safe state latches when the link
                             reaches it (inf = no trip)
    ``u_chopper``      V     the brake chopper switches ``r_chopper`` across the link for
                             a control period when the link is at or above it at the
                             period's start (inf = no chopper)
    ``r_chopper``      ohm   brake resistor
    =================  ====  ==============================================================

    The link is stepped once per control period with the inverter's mean DC current over
    it (the switched legs' phase currents, trapezoidal: ``hil.plant.dc_link``); the motor
    sees the link voltage of the period's start.
    """

    capacitance: float
    r_source: float
    rectifier: bool = True
    u_trip: float = math.inf
    u_chopper: float = math.inf
    r_chopper: float = math.inf

    def __post_init__(self) -> None:
        _positive(self, "capacitance", "r_source")
        for name in ("u_trip", "u_chopper", "r_chopper"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and value > 0 and not math.isnan(value)):
                raise ValueError(f"{name} must be > 0 (inf = off), got {value!r}")
        if math.isfinite(self.u_chopper) and not math.isfinite(self.r_chopper):
            raise ValueError("a brake chopper (u_chopper) needs r_chopper")


@dataclass(frozen=True, slots=True, kw_only=True)
class SensorParams:
    """Phase-current sensors (noise, then ADC) and incremental encoder.

    =====================  =====  ===============================================
    ``current_noise_std``  A      standard deviation of white sensor noise
    ``adc_lsb``            A      current per ADC code
    ``adc_bits``           1      signed ADC resolution (codes -2^(b-1)..2^(b-1)-1)
    ``encoder_counts``     1      counts per mechanical revolution
    =====================  =====  ===============================================
    """

    current_noise_std: float = 0.05
    adc_lsb: float = 1.0 / 32.0
    adc_bits: int = 12
    encoder_counts: int = 65536

    def __post_init__(self) -> None:
        if not (math.isfinite(self.current_noise_std) and self.current_noise_std >= 0.0):
            raise ValueError(f"current_noise_std must be >= 0, got {self.current_noise_std!r}")
        _positive(self, "adc_lsb")
        if not 2 <= self.adc_bits <= 16:
            raise ValueError(f"adc_bits must be 2..16, got {self.adc_bits!r}")
        if not 4 <= self.encoder_counts <= 65536:
            raise ValueError(f"encoder_counts must be 4..65536, got {self.encoder_counts!r}")

    @property
    def adc_code_min(self) -> int:
        """Smallest ADC code."""
        return -(1 << (self.adc_bits - 1))

    @property
    def adc_code_max(self) -> int:
        """Largest ADC code."""
        return (1 << (self.adc_bits - 1)) - 1


@dataclass(frozen=True, slots=True, kw_only=True)
class LoadProfile:
    """Active (gravity-like) load torque: steps and linear ramps over time.

    ``t_load_initial`` (N*m) holds from t = 0; each ``(time_s, t_load_nm)`` pair of
    ``steps`` sets the torque from that time on; each ``(start_s, end_s, t_load_nm)`` of
    ``ramps`` moves it linearly from its value at ``start_s`` to ``t_load_nm`` at ``end_s``
    (held after). A step may not fall inside a ramp, nor two ramps overlap. A table of
    points is steps and ramps (:func:`table_profile`).

    ==================  ======  ===========================================================
    field               unit    meaning
    ==================  ======  ===========================================================
    ``t_load_initial``  N*m     torque from t = 0
    ``steps``           s, N*m  ``(time, torque)``: the torque from that time on
    ``ramps``           s, N*m  ``(start, end, torque)``: linear to ``torque`` at ``end``
    ==================  ======  ===========================================================

    Examples
    --------
    >>> load = LoadProfile(steps=((0.1, 0.4),), ramps=((0.2, 0.3, -0.2),))
    >>> [round(load.at(t), 6) for t in (0.05, 0.15, 0.25, 0.35)]
    [0.0, 0.4, 0.1, -0.2]
    """

    t_load_initial: float = 0.0
    steps: tuple[tuple[float, float], ...] = ()
    ramps: tuple[tuple[float, float, float], ...] = ()

    def __post_init__(self) -> None:
        times = [t for t, _ in self.steps]
        if any(t < 0.0 for t in times) or times != sorted(times):
            raise ValueError(f"load steps must have increasing times >= 0, got {self.steps!r}")
        windows = sorted((a, b) for a, b, _ in self.ramps)
        for a, b in windows:
            if not (math.isfinite(a) and math.isfinite(b) and 0.0 <= a < b):
                raise ValueError(f"a load ramp needs 0 <= start < end, got [{a!r}, {b!r}]")
        for (_, b0), (a1, _) in itertools.pairwise(windows):
            if a1 < b0:
                raise ValueError(f"load ramps overlap: one ends at {b0!r} s, the next starts "
                                 f"at {a1!r} s")
        for t in times:
            for a, b in windows:
                if a < t < b:
                    raise ValueError(f"a load step at {t!r} s falls inside the ramp "
                                     f"[{a!r}, {b!r}] s")

    def breakpoints(self) -> tuple[tuple[float, float, float], ...]:
        """``(time s, torque N*m, slope N*m/s)`` from each change on, in time order: the
        torque after ``time`` is ``torque + slope * (t - time)`` until the next one (at
        equal times the later entry holds: a step at a ramp's end replaces its value)."""
        events = sorted([(t, 0, t, torque) for t, torque in self.steps]
                        + [(a, 1, b, torque) for a, b, torque in self.ramps],
                        key=lambda e: (e[0], e[1]))  # a step first, a ramp from its value
        out: list[tuple[float, float, float]] = []
        value = self.t_load_initial
        for t, kind, end, torque in events:
            if kind == 0:
                out.append((t, torque, 0.0))
            else:
                out.append((t, value, (torque - value) / (end - t)))
                out.append((end, torque, 0.0))
            value = torque
        out.sort(key=lambda e: e[0])  # stable: entries at equal times keep their order
        return tuple(out)

    def at(self, t: float) -> float:
        """Load torque at time ``t`` (N*m)."""
        value = self.t_load_initial
        for time, torque, slope in self.breakpoints():
            if t >= time:
                value = torque + slope * (t - time)
            else:
                break
        return value

    def change_times(self) -> tuple[float, ...]:
        """Times at which the torque changes or starts or stops ramping (s)."""
        return tuple(t for t, _, _ in self.breakpoints())


def table_profile(t_load_initial: float,
                  points: tuple[tuple[float, float], ...]) -> LoadProfile:
    """A load table: linear between consecutive ``(time s, torque N*m)`` points (times
    strictly increasing), a step to the first point's torque at its time, held after the
    last.

    Examples
    --------
    >>> load = table_profile(0.0, ((0.1, 0.2), (0.2, 0.4)))
    >>> [round(load.at(t), 6) for t in (0.05, 0.1, 0.15, 0.3)]
    [0.0, 0.2, 0.3, 0.4]
    """
    if not points:
        return LoadProfile(t_load_initial=t_load_initial)
    times = [t for t, _ in points]
    if any(b <= a for a, b in itertools.pairwise(times)):
        raise ValueError(f"load table times must increase strictly, got {times!r}")
    ramps = tuple((a, b, torque) for (a, _), (b, torque) in itertools.pairwise(points))
    return LoadProfile(t_load_initial=t_load_initial, steps=(points[0],), ramps=ramps)


class Integrator(enum.Enum):
    """How the plant advances over a constant-voltage interval (``[plant] integrator``)."""

    CLOSED_FORM = "closed_form"
    """The interval solution (:mod:`hil.plant.interval`) where it applies, RK4 elsewhere."""
    RK4 = "rk4"
    """RK4 on sub-steps of at most 5 µs everywhere (the reference path)."""


class SafeState(enum.Enum):
    """What the power stage does once a protection has latched (``[safety] safe_state``)."""

    ASC = "asc"
    """Active short circuit: the three lower switches on (000; 111 is the same circuit)."""
    FREEWHEEL = "freewheel"
    """Inverter disabled: all six switches off, currents through the free-wheeling diodes."""


class MissedCommand(enum.Enum):
    """What a real-time tick without a fresh command applies (``[safety] missed_command``)."""

    HOLD = "hold"
    """The previous command again (an FCS-MPC vector then acts for two periods), for at most
    ``[safety] hold_max_ticks`` ticks in a row; zero voltage after that."""
    ZERO = "zero"
    """Zero voltage for that tick: vector 000, or equal duties (50 %) for PWM."""
    SAFE = "safe"
    """The safe state's physics for that tick, not latched."""


class LatchCause(enum.IntFlag):
    """Why the plant's protection latched (bits of ``n[LATCH]`` and the ``latch`` trace column)."""

    NONE = 0
    OVER_CURRENT = 1 << 0
    """A phase current exceeded ``i_trip`` (checked on every integration sub-step)."""
    OVER_SPEED = 1 << 1
    """``|omega|`` exceeded ``omega_trip`` (checked on every integration sub-step)."""
    WATCHDOG = 1 << 2
    """No command for ``[timing] watchdog_ticks`` ticks (plant node)."""
    DISABLE = 1 << 3
    """The firmware asked for the safe state (command ``enable`` = False)."""
    FAULT = 1 << 4
    """An external fault (a peer reporting FAULT, a fault injection)."""
    OVER_VOLTAGE = 1 << 5
    """The DC link exceeded its over-voltage trip (DC-link model)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class SafetyParams:
    """Protection of the emulated power stage (``[safety]``).

    ==================  =====  ==========================================================
    field               unit   meaning
    ==================  =====  ==========================================================
    ``safe_state``      -      what a latch applies: :class:`SafeState`
    ``i_trip``          A      hardware over-current trip on the peak phase current
                               (inf = off); the config default is 90 % of the ADC's
                               full scale (57.6 A for 12 bits at 1/32 A)
    ``omega_trip``      rad/s  over-speed trip on ``|omega|`` (inf = off); the config
                               default is the speed whose line back-EMF amplitude equals
                               u_dc, u_dc / (sqrt(3) p psi_p) (594 rad/s for the paper's
                               motor at 48 V): above it a disabled inverter rectifies
    ``missed_command``  -      what a real-time tick without a fresh command applies
    ``hold_max_ticks``  -      ``"hold"``: ticks in a row a command is held, then zero
                               voltage until a fresh one (a stalled controller never
                               leaves an active vector on)
    ``safe_hold_s``     s      simulated time the plant keeps stepping in the safe state
                               after a watchdog trip before it ends the run (so the
                               trace shows the currents decaying)
    ==================  =====  ==========================================================

    Both trips are checked after every integration sub-step (at most ``h_max`` = 5 µs
    apart), so they latch within one control period; a latch holds until
    :meth:`~hil.plant.emulator.PlantEmulator.reset_latch` (``BenchControl RESET``).
    """

    safe_state: SafeState = SafeState.ASC
    i_trip: float = math.inf
    omega_trip: float = math.inf
    missed_command: MissedCommand = MissedCommand.ZERO
    safe_hold_s: float = 0.005
    hold_max_ticks: int = 1

    def __post_init__(self) -> None:
        for name in ("i_trip", "omega_trip"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and value > 0.0 and not math.isnan(value)):
                raise ValueError(f"{name} must be > 0 (inf = off), got {value!r}")
        if not (math.isfinite(self.safe_hold_s) and self.safe_hold_s >= 0.0):
            raise ValueError(f"safe_hold_s must be finite and >= 0, got {self.safe_hold_s!r}")
        if self.hold_max_ticks < 1:
            raise ValueError(f"hold_max_ticks must be >= 1, got "
                             f"{self.hold_max_ticks!r}")
