"""Physical faults of the emulated drive: sensors, power stage, mechanics (pure plant).

API for the fault schedule (``hil/faults``) and anyone driving the plant directly:

1. Describe each fault with one small frozen dataclass below (SI units, parameters in
   its docstring): sensors :class:`CurrentOffset`, :class:`CurrentGain`,
   :class:`CurrentNoise`, :class:`CurrentStuck`, :class:`EncoderGlitch`,
   :class:`EncoderFreeze`, :class:`EncoderNoise`; power stage :class:`OpenPhase`,
   :class:`GateStuck`, :class:`DcLinkSag`; mechanics :class:`Stall`,
   :class:`LoadImpulse`. ``KINDS`` maps the fixed kind names (``"open_phase"``, ...) to
   the classes; :func:`fault_from_params` builds one from a kind name and a dict of
   parameters (what a ``[[faults]]`` entry or ``--fault KIND@...:k=v`` carries), raising
   ``ValueError`` naming the bad parameter.
2. Put each into a :class:`FaultWindow` (``start_s``, ``duration_s`` or None = to the end,
   simulated seconds) and the windows into a :class:`PlantFaultSchedule`.
3. Hand the schedule to the plant: ``build_plant(config, faults=schedule)`` /
   ``simulate(config, faults=schedule)`` (:mod:`hil.runtime.offline`) and
   ``PlantNode(..., faults=schedule)`` (:mod:`hil.runtime.plant_node`), or
   ``PlantEmulator(..., faults=schedule)`` directly.

Timing (deterministic, identical offline and in the plant node, so a lockstep fault run
equals its offline twin bit for bit): a window acts on the control steps k whose start
t_k = k T lies in [start_s, start_s + duration_s) (to 1e-9 of a period), i.e. faults
switch at the control instants at or after their times. Power-stage and mechanical
faults act over the whole period k; sensor faults act on measurement k (sampled at
t_k). The emulator writes the active set into its buffers right before the step that
needs it (:meth:`PlantFaultSchedule.update`); random faults draw from their own
generator seeded by the fault's ``seed``, one draw per measurement while active.

Where several windows act on the same thing, the later window in the schedule wins.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.plant import layout as lay
from hil.plant.circuit import LEG_HIGH, LEG_LOW, LEG_OFF, LEG_OPEN

if TYPE_CHECKING:
    from firmware_model.jit import FloatBuffer, IntBuffer


class Phase(enum.Enum):
    """A motor phase / inverter leg."""

    A = "a"
    B = "b"
    C = "c"

    @property
    def index(self) -> int:
        """0, 1, 2."""
        return "abc".index(self.value)


class SensedPhase(enum.Enum):
    """A phase with a current sensor (the bench measures i_a and i_b)."""

    A = "a"
    B = "b"

    @property
    def index(self) -> int:
        """0, 1."""
        return "ab".index(self.value)


class GateState(enum.Enum):
    """What a stuck leg does (``gate_stuck``)."""

    HIGH = "high"
    """Upper switch stuck on: the terminal at u_dc whatever the command."""
    LOW = "low"
    """Lower switch stuck on: the terminal at 0 V."""
    OFF = "off"
    """Both switches stuck off: the leg conducts through its diodes only."""


def _coerce(obj: object, name: str, enum_cls: type[enum.Enum]) -> None:
    """Accept the enum's value (e.g. ``"a"``) for an enum field."""
    value = getattr(obj, name)
    if not isinstance(value, enum_cls):
        try:
            object.__setattr__(obj, name, enum_cls(str(value).lower()))
        except ValueError:
            choices = ", ".join(str(m.value) for m in enum_cls)
            raise ValueError(f"{name} must be one of {choices}, got {value!r}") from None


def _finite(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not math.isfinite(value):
            raise ValueError(f"{name} must be a finite number, got {value!r}")


@dataclass(frozen=True, slots=True, kw_only=True)
class CurrentOffset:
    """``current_offset``: the sensor of ``phase`` reads ``offset`` A too much.

    ==========  =====  ==================================
    ``phase``   -      ``"a"`` or ``"b"`` (sensed phases)
    ``offset``  A      added to the measured current
    ==========  =====  ==================================
    """

    phase: SensedPhase = SensedPhase.A
    offset: float = 1.0

    def __post_init__(self) -> None:
        _coerce(self, "phase", SensedPhase)
        _finite(self, "offset")


@dataclass(frozen=True, slots=True, kw_only=True)
class CurrentGain:
    """``current_gain``: the sensor of ``phase`` reads ``gain`` times the true current.

    =========  ===  ==========================
    ``phase``  -    ``"a"`` or ``"b"``
    ``gain``   1    measured / true current
    =========  ===  ==========================
    """

    phase: SensedPhase = SensedPhase.A
    gain: float = 1.1

    def __post_init__(self) -> None:
        _coerce(self, "phase", SensedPhase)
        _finite(self, "gain")


@dataclass(frozen=True, slots=True, kw_only=True)
class CurrentNoise:
    """``current_noise``: extra white noise on the sensor of ``phase``.

    =========  ===  =====================================================
    ``phase``  -    ``"a"`` or ``"b"``
    ``std``    A    standard deviation, on top of ``[sensors]`` noise
    ``seed``   1    seed of this fault's own generator (one draw a step)
    =========  ===  =====================================================
    """

    phase: SensedPhase = SensedPhase.A
    std: float = 0.5
    seed: int = 0

    def __post_init__(self) -> None:
        _coerce(self, "phase", SensedPhase)
        _finite(self, "std")
        if self.std < 0.0:
            raise ValueError(f"std must be >= 0, got {self.std!r}")


@dataclass(frozen=True, slots=True, kw_only=True)
class CurrentStuck:
    """``current_stuck``: the sensor of ``phase`` keeps reading one value.

    =========  ===  ===================================================================
    ``phase``  -    ``"a"`` or ``"b"``
    ``value``  A    the reading it sticks at; None = the last reading before the fault
    =========  ===  ===================================================================
    """

    phase: SensedPhase = SensedPhase.A
    value: float | None = None

    def __post_init__(self) -> None:
        _coerce(self, "phase", SensedPhase)
        if self.value is not None:
            _finite(self, "value")


@dataclass(frozen=True, slots=True, kw_only=True)
class EncoderGlitch:
    """``encoder_glitch``: the encoder count jumps by ``counts`` (and stays shifted while
    the window lasts; a window of one period is a single-sample glitch).

    ==========  =====  ===========================
    ``counts``  count  the jump (may be negative)
    ==========  =====  ===========================
    """

    counts: int = 100

    def __post_init__(self) -> None:
        if isinstance(self.counts, bool) or not isinstance(self.counts, int):
            raise ValueError(f"counts must be an integer, got {self.counts!r}")


@dataclass(frozen=True, slots=True, kw_only=True)
class EncoderFreeze:
    """``encoder_freeze``: the encoder keeps sending the last count before the fault."""


@dataclass(frozen=True, slots=True, kw_only=True)
class EncoderNoise:
    """``encoder_noise``: the count is off by round(std_counts * N(0, 1)) each sample.

    ==============  =====  ======================================
    ``std_counts``  count  standard deviation
    ``seed``        1      seed of this fault's own generator
    ==============  =====  ======================================
    """

    std_counts: float = 2.0
    seed: int = 0

    def __post_init__(self) -> None:
        _finite(self, "std_counts")
        if self.std_counts < 0.0:
            raise ValueError(f"std_counts must be >= 0, got {self.std_counts!r}")


@dataclass(frozen=True, slots=True, kw_only=True)
class OpenPhase:
    """``open_phase``: leg ``phase`` disconnected; its current is exactly zero, the other
    two carry equal and opposite currents (:mod:`hil.plant.stage`)."""

    phase: Phase = Phase.A

    def __post_init__(self) -> None:
        _coerce(self, "phase", Phase)


@dataclass(frozen=True, slots=True, kw_only=True)
class GateStuck:
    """``gate_stuck``: leg ``phase`` ignores its gate command.

    =========  ===  =========================================
    ``phase``  -    ``"a"``, ``"b"`` or ``"c"``
    ``state``  -    ``"high"``, ``"low"`` or ``"off"`` (diodes)
    =========  ===  =========================================
    """

    phase: Phase = Phase.A
    state: GateState = GateState.HIGH

    def __post_init__(self) -> None:
        _coerce(self, "phase", Phase)
        _coerce(self, "state", GateState)


@dataclass(frozen=True, slots=True, kw_only=True)
class DcLinkSag:
    """``dc_link_sag``: the DC-link voltage falls to ``u_dc`` (linearly over ``ramp_s``,
    then held); back to the nominal value when the window ends. The firmware keeps
    believing the nominal value.

    ===========  ===  ==================================================
    ``u_dc``     V    the sagged DC-link voltage (> 0)
    ``ramp_s``   s    time to fall from nominal to ``u_dc`` (0 = a step)
    ===========  ===  ==================================================
    """

    u_dc: float = 24.0
    ramp_s: float = 0.0

    def __post_init__(self) -> None:
        _finite(self, "u_dc", "ramp_s")
        if self.u_dc <= 0.0 or self.ramp_s < 0.0:
            raise ValueError(f"need u_dc > 0 and ramp_s >= 0, got {self.u_dc!r}, "
                             f"{self.ramp_s!r}")


@dataclass(frozen=True, slots=True, kw_only=True)
class Stall:
    """``stall``: the rotor is locked (omega = 0, theta held) while the window lasts; the
    kinetic energy at the onset goes into the brake. Currents still flow."""


@dataclass(frozen=True, slots=True, kw_only=True)
class LoadImpulse:
    """``load_impulse``: an extra load torque while the window lasts.

    ==========  =====  ========================================
    ``torque``  N*m    added to the scenario's load (active)
    ==========  =====  ========================================
    """

    torque: float = 0.5

    def __post_init__(self) -> None:
        _finite(self, "torque")


PlantFault = (CurrentOffset | CurrentGain | CurrentNoise | CurrentStuck | EncoderGlitch
              | EncoderFreeze | EncoderNoise | OpenPhase | GateStuck | DcLinkSag | Stall
              | LoadImpulse)

KINDS: dict[str, type[Any]] = {
    "current_offset": CurrentOffset, "current_gain": CurrentGain,
    "current_noise": CurrentNoise, "current_stuck": CurrentStuck,
    "encoder_glitch": EncoderGlitch, "encoder_freeze": EncoderFreeze,
    "encoder_noise": EncoderNoise, "open_phase": OpenPhase, "gate_stuck": GateStuck,
    "dc_link_sag": DcLinkSag, "stall": Stall, "load_impulse": LoadImpulse,
}
"""Fault kind name -> dataclass."""

_SENSOR = (CurrentOffset, CurrentGain, CurrentNoise, CurrentStuck, EncoderGlitch,
           EncoderFreeze, EncoderNoise)


def fault_from_params(kind: str, params: dict[str, Any]) -> Any:
    """The fault of kind ``kind`` with ``params`` (strings for enums, numbers SI).

    Raises
    ------
    ValueError
        Unknown kind or parameter, or a bad value (the message names it).
    """
    cls = KINDS.get(kind)
    if cls is None:
        raise ValueError(f"unknown plant fault kind {kind!r} (one of {', '.join(KINDS)})")
    names = {f.name: f for f in fields(cls)}
    values: dict[str, Any] = {}
    for key, raw in params.items():
        if key not in names:
            raise ValueError(f"{kind}: unknown parameter {key!r} "
                             f"(parameters: {', '.join(names) or 'none'})")
        value: Any = raw
        if key == "phase":
            enum_cls = SensedPhase if cls in _SENSOR else Phase
            try:
                value = enum_cls(str(raw).lower())
            except ValueError:
                choices = ", ".join(m.value for m in enum_cls)
                raise ValueError(f"{kind}: phase must be one of {choices}, got "
                                 f"{raw!r}") from None
        elif key == "state":
            try:
                value = GateState(str(raw).lower())
            except ValueError:
                raise ValueError(f"{kind}: state must be high, low or off, got "
                                 f"{raw!r}") from None
        elif key in ("counts", "seed") and isinstance(raw, float) and raw.is_integer():
            value = int(raw)
        values[key] = value
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{kind}: {exc}") from exc


def kind_of(fault: object) -> str:
    """The kind name of a fault dataclass."""
    for name, cls in KINDS.items():
        if isinstance(fault, cls):
            return name
    raise TypeError(f"not a plant fault: {fault!r}")


@dataclass(frozen=True, slots=True, kw_only=True)
class FaultWindow:
    """One fault over ``[start_s, start_s + duration_s)`` of simulated time (s);
    ``duration_s`` None = to the end of the run."""

    fault: Any
    start_s: float
    duration_s: float | None = None

    def __post_init__(self) -> None:
        kind_of(self.fault)
        if not (math.isfinite(self.start_s) and self.start_s >= 0.0):
            raise ValueError(f"start_s must be finite and >= 0, got {self.start_s!r}")
        if self.duration_s is not None and not (math.isfinite(self.duration_s)
                                                and self.duration_s > 0.0):
            raise ValueError(f"duration_s must be finite and > 0, got {self.duration_s!r}")

    def steps(self, period: float) -> tuple[int, float]:
        """First step it acts on and the step it stops at (inf = never), for ``period``."""
        first = math.ceil(self.start_s / period - 1e-9)
        if self.duration_s is None:
            return first, math.inf
        return first, float(math.ceil((self.start_s + self.duration_s) / period - 1e-9))


@dataclass(frozen=True, slots=True)
class PlantFaultSchedule:
    """The plant's faults over a run (see the module docstring)."""

    windows: tuple[FaultWindow, ...] = ()

    def __bool__(self) -> bool:
        return bool(self.windows)


class FaultRunner:
    """Applies a :class:`PlantFaultSchedule` to one run of a plant (owned by the emulator).

    Parameters
    ----------
    schedule : PlantFaultSchedule
        The faults.
    period : float
        Control period (s).
    u_dc : float
        Nominal DC-link voltage (V).
    supply : int
        Where ``dc_link_sag`` writes the voltage: ``layout.U_DC`` (the ideal source, the
        default) or ``layout.DC_SRC`` (the supply behind the DC-link model).
    """

    def __init__(self, schedule: PlantFaultSchedule, period: float, u_dc: float, *,
                 supply: int = lay.U_DC) -> None:
        self.supply = supply
        self.windows = schedule.windows
        self.period = period
        self.u_dc = u_dc
        self.spans = [w.steps(period) for w in self.windows]
        self.sensor = [isinstance(w.fault, _SENSOR) for w in self.windows]
        self.rngs = [np.random.default_rng(getattr(w.fault, "seed", 0)) for w in self.windows]
        self.onset: dict[int, Any] = {}
        self.next_step: float = 0.0
        """The step at which :meth:`update` must run next (inf = never)."""

    def _active(self, k: int, sensor: bool) -> list[int]:
        return [i for i, (first, stop) in enumerate(self.spans)
                if self.sensor[i] == sensor and first <= k < stop]

    def update(self, k: int, f: FloatBuffer, n: IntBuffer) -> None:
        """Write the faults acting on step k (power, mechanics) and on the measurement
        taken at its end (sensors, step k + 1) into the plant's buffers."""
        power = self._active(k, sensor=False)
        sensor = self._active(k + 1, sensor=True)
        per_step = False
        # power stage and mechanics over step k
        legs = [0, 0, 0]
        u_dc = self.u_dc
        stall = 0
        extra = 0.0
        for i in power:
            fault = self.windows[i].fault
            if isinstance(fault, OpenPhase):
                legs[fault.phase.index] = 1 + LEG_OPEN
            elif isinstance(fault, GateStuck):
                if legs[fault.phase.index] != 1 + LEG_OPEN:
                    mode = {GateState.HIGH: LEG_HIGH, GateState.LOW: LEG_LOW,
                            GateState.OFF: LEG_OFF}[fault.state]
                    legs[fault.phase.index] = 1 + mode
            elif isinstance(fault, DcLinkSag):
                elapsed = (k - self.spans[i][0]) * self.period
                if fault.ramp_s > 0.0 and elapsed < fault.ramp_s:
                    u_dc = self.u_dc + (fault.u_dc - self.u_dc) * elapsed / fault.ramp_s
                    per_step = True
                else:
                    u_dc = fault.u_dc
            elif isinstance(fault, Stall):
                stall = 1
            elif isinstance(fault, LoadImpulse):
                extra += fault.torque
        for x in range(3):
            n[lay.LEG_FAULT + x] = legs[x]
        f[self.supply] = u_dc
        if stall and not n[lay.STALL]:
            f[lay.OMEGA] = 0.0  # the brake locks the rotor at once
        n[lay.STALL] = stall
        f[lay.T_EXTRA] = extra
        # sensors for the measurement at t_{k+1}
        gain = [1.0, 1.0]
        offset = [0.0, 0.0]
        noise = [0.0, 0.0]
        stuck = [math.nan, math.nan]
        enc_mode, enc_value = 0, 0
        onset = self.onset
        for i in list(onset):
            if i not in sensor:
                del onset[i]
        for i in sensor:
            fault = self.windows[i].fault
            if isinstance(fault, CurrentGain):
                gain[fault.phase.index] = fault.gain
            elif isinstance(fault, CurrentOffset):
                offset[fault.phase.index] = fault.offset
            elif isinstance(fault, CurrentNoise):
                noise[fault.phase.index] = fault.std * float(self.rngs[i].standard_normal())
                per_step = True
            elif isinstance(fault, CurrentStuck):
                j = fault.phase.index
                if i not in onset:
                    onset[i] = (fault.value if fault.value is not None
                                else float(n[lay.MEAS + j]) * float(f[lay.LSB]))
                stuck[j] = onset[i]
            elif isinstance(fault, EncoderGlitch):
                if enc_mode != 2:
                    enc_mode, enc_value = 1, enc_value + fault.counts
            elif isinstance(fault, EncoderNoise):
                if enc_mode != 2:
                    draw = round(fault.std_counts * float(self.rngs[i].standard_normal()))
                    enc_mode, enc_value = 1, enc_value + draw
                per_step = True
            elif isinstance(fault, EncoderFreeze):
                if i not in onset:
                    onset[i] = int(n[lay.MEAS + 2])
                enc_mode, enc_value = 2, onset[i]
        neutral = (gain == [1.0, 1.0] and offset == [0.0, 0.0] and noise == [0.0, 0.0]
                   and all(math.isnan(v) for v in stuck))
        n[lay.SENSOR_FAULT] = 0 if neutral else 1
        for j in range(2):
            f[lay.FI_GAIN + j] = gain[j]
            f[lay.FI_OFFSET + j] = offset[j]
            f[lay.FI_NOISE + j] = noise[j]
            f[lay.FI_STUCK + j] = stuck[j]
        n[lay.ENC_FAULT] = enc_mode
        n[lay.ENC_OFFSET] = enc_value % int(n[lay.ENC_COUNTS]) if enc_mode == 1 else enc_value
        # when to come back: the next window edge (sensor edges one step earlier)
        bounds = [b for i, (first, stop) in enumerate(self.spans)
                  for b in (first - self.sensor[i], stop - self.sensor[i]) if b > k]
        self.next_step = k + 1.0 if per_step else float(min(bounds, default=math.inf))
