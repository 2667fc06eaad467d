"""The fault schedule: one list of faults from three sources, validated up front.

Sources, concatenated in this order (and echoed in ``metrics.json``):

1. ``[[scenario.faults]]`` tables of the config's scenario,
2. ``[[faults]]`` tables of a fault file (``--faults FILE``, examples in
   ``bench_configs/faults/``),
3. the repeatable command-line form ``--fault KIND@START_S[+DURATION_S][:k=v,...]``,
   e.g. ``--fault drop@0:every=25,target=measurement``.

Every entry has a ``kind``, a ``start_s`` and an optional ``duration_s`` (absent = to the
end of the run), all in *simulated* seconds, plus the parameters of its kind
(:data:`KINDS`). A bad kind or parameter is a :class:`~hil.errors.ConfigError` naming the
source and the entry, with a did-you-mean suggestion.

Examples
--------
>>> entry = parse_cli_fault("drop@0:every=25,target=measurement")
>>> entry.kind, entry.start_s, entry.duration_s, entry.param("every")
(<FaultKind.DROP: 'drop'>, 0.0, None, 25)
>>> entry.active(0.5)
True
"""

from __future__ import annotations

import difflib
import enum
import math
from dataclasses import dataclass, field
from typing import Any

from hil.errors import ConfigError


class FaultClass(enum.Enum):
    """Where a fault acts."""

    LINK = "link"
    SENSOR = "sensor"
    POWER_STAGE = "power_stage"
    MECHANICS = "mechanics"


class FaultKind(enum.Enum):
    """Every injectable fault (names fixed by the issue)."""

    DROP = "drop"
    DELAY = "delay"
    DUPLICATE = "duplicate"
    REORDER = "reorder"
    CORRUPT_CRC = "corrupt_crc"
    STALE_COUNTER = "stale_counter"
    REPLAY = "replay"
    BABBLE = "babble"
    SILENCE = "silence"
    CURRENT_OFFSET = "current_offset"
    CURRENT_GAIN = "current_gain"
    CURRENT_NOISE = "current_noise"
    CURRENT_STUCK = "current_stuck"
    ENCODER_GLITCH = "encoder_glitch"
    ENCODER_FREEZE = "encoder_freeze"
    ENCODER_NOISE = "encoder_noise"
    OPEN_PHASE = "open_phase"
    GATE_STUCK = "gate_stuck"
    DC_LINK_SAG = "dc_link_sag"
    STALL = "stall"
    LOAD_IMPULSE = "load_impulse"

    @property
    def fault_class(self) -> FaultClass:
        """Link, sensor, power stage or mechanics."""
        return KINDS[self].fault_class


class Mode(enum.Enum):
    """Run modes a fault kind can be injected in."""

    OFFLINE = "offline"
    LOCKSTEP = "lockstep"
    REALTIME = "realtime"


_ALL_MODES = (Mode.OFFLINE, Mode.LOCKSTEP, Mode.REALTIME)
_BUS_MODES = (Mode.LOCKSTEP, Mode.REALTIME)

MEASUREMENT_TARGET = "measurement"
COMMAND_TARGET = "command"

PHASES = ("a", "b", "c")


@dataclass(frozen=True, slots=True)
class Param:
    """One parameter of a fault kind: type, default (None = required), range, meaning."""

    kind: type
    default: Any = None
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] | None = None
    doc: str = ""
    required: bool = False


@dataclass(frozen=True, slots=True)
class KindSpec:
    """What a fault kind takes and where it can act."""

    fault_class: FaultClass
    params: dict[str, Param]
    modes: tuple[Mode, ...]
    doc: str
    one_of: tuple[str, ...] = ()
    """Exactly one of these parameters must be given."""


_TARGET = Param(str, MEASUREMENT_TARGET,
                doc='"measurement", "command" or a DBC message name (default measurement)')


def _every(default: int | None, doc: str = "act on every N-th frame of the window") -> Param:
    return Param(int, default, lo=1, doc=doc)


KINDS: dict[FaultKind, KindSpec] = {
    FaultKind.DROP: KindSpec(
        FaultClass.LINK, {"target": _TARGET, "every": _every(None, "drop every N-th frame"),
                          "rate": Param(float, None, lo=0.0, hi=1.0,
                                        doc="drop each frame with probability p (seeded)")},
        _ALL_MODES, "the sender does not send the frame", one_of=("every", "rate")),
    FaultKind.DELAY: KindSpec(
        FaultClass.LINK, {"target": _TARGET,
                          "periods": Param(int, 1, lo=1, hi=1000,
                                           doc="control periods each frame is held back"),
                          "every": _every(1)},
        _ALL_MODES, "the sender sends the frame N control periods late"),
    FaultKind.DUPLICATE: KindSpec(
        FaultClass.LINK, {"target": _TARGET, "every": _every(1)},
        _ALL_MODES, "the sender sends the frame twice"),
    FaultKind.REORDER: KindSpec(
        FaultClass.LINK, {"target": _TARGET, "every": _every(2, "swap every N-th frame with "
                                                                 "the next one")},
        _ALL_MODES, "the sender swaps a frame and its successor"),
    FaultKind.CORRUPT_CRC: KindSpec(
        FaultClass.LINK, {"target": _TARGET, "every": _every(1)},
        _ALL_MODES, "the frame goes out with a wrong E2E CRC"),
    FaultKind.STALE_COUNTER: KindSpec(
        FaultClass.LINK, {"target": _TARGET, "every": _every(1)},
        _ALL_MODES, "the frame repeats the previous E2E counter (valid CRC)"),
    FaultKind.REPLAY: KindSpec(
        FaultClass.LINK, {"target": _TARGET, "every": _every(1),
                          "age": Param(int, 10, lo=1, hi=255,
                                       doc="the replayed frame is this many frames old")},
        _ALL_MODES, "an old frame (valid CRC, old counter) is sent again after the current one"),
    FaultKind.BABBLE: KindSpec(
        FaultClass.LINK, {"target": Param(str, MEASUREMENT_TARGET,
                                          doc="message name or measurement/command whose ID "
                                              "is flooded"),
                          "rate_hz": Param(float, 1000.0, lo=1.0, hi=20000.0,
                                           doc="frames per wall-clock second"),
                          "payload": Param(str, "random", choices=("random", "zeros"),
                                           doc="payload bytes of the flood frames")},
        (Mode.REALTIME,), "a third node floods an identifier"),
    FaultKind.SILENCE: KindSpec(
        FaultClass.LINK, {"target": Param(str, MEASUREMENT_TARGET,
                                          doc='"measurement" (the plant falls silent) or '
                                              '"command" (the firmware does)')},
        _ALL_MODES, "a node stops sending (control frames, heartbeats, telemetry)"),
    FaultKind.CURRENT_OFFSET: KindSpec(
        FaultClass.SENSOR, {"phase": Param(str, "a", choices=("a", "b")),
                            "offset": Param(float, None, lo=-64.0, hi=64.0, required=True,
                                            doc="A added to the measured phase current")},
        _ALL_MODES, "current sensor offset"),
    FaultKind.CURRENT_GAIN: KindSpec(
        FaultClass.SENSOR, {"phase": Param(str, "a", choices=("a", "b")),
                            "gain": Param(float, None, lo=-10.0, hi=10.0, required=True,
                                          doc="factor on the measured phase current")},
        _ALL_MODES, "current sensor gain error"),
    FaultKind.CURRENT_NOISE: KindSpec(
        FaultClass.SENSOR, {"phase": Param(str, "a", choices=("a", "b")),
                            "std": Param(float, None, lo=0.0, hi=64.0, required=True,
                                         doc="A, extra Gaussian noise (seeded)")},
        _ALL_MODES, "extra current sensor noise"),
    FaultKind.CURRENT_STUCK: KindSpec(
        FaultClass.SENSOR, {"phase": Param(str, "a", choices=("a", "b")),
                            "value": Param(float, None, lo=-64.0, hi=64.0,
                                           doc="A it reads (default: its last reading)")},
        _ALL_MODES, "the phase current reading freezes"),
    FaultKind.ENCODER_GLITCH: KindSpec(
        FaultClass.SENSOR, {"counts": Param(int, None, lo=-32768, hi=32767, required=True,
                                            doc="jump of the encoder reading, counts")},
        _ALL_MODES, "the encoder reading jumps by N counts (from start_s on)"),
    FaultKind.ENCODER_FREEZE: KindSpec(
        FaultClass.SENSOR, {}, _ALL_MODES, "the encoder reading freezes"),
    FaultKind.ENCODER_NOISE: KindSpec(
        FaultClass.SENSOR, {"std_counts": Param(float, None, lo=0.0, hi=10000.0,
                                                required=True,
                                                doc="counts, Gaussian noise on the reading "
                                                    "(seeded)")},
        _ALL_MODES, "encoder reading noise"),
    FaultKind.OPEN_PHASE: KindSpec(
        FaultClass.POWER_STAGE, {"phase": Param(str, "a", choices=PHASES)},
        _ALL_MODES, "one inverter leg disconnected: its current exactly zero"),
    FaultKind.GATE_STUCK: KindSpec(
        FaultClass.POWER_STAGE, {"phase": Param(str, "a", choices=PHASES),
                                 "state": Param(str, "high", choices=("high", "low", "off"),
                                                doc="upper switch on, lower on, or both off")},
        _ALL_MODES, "one leg ignores its gate command"),
    FaultKind.DC_LINK_SAG: KindSpec(
        FaultClass.POWER_STAGE, {"u_dc": Param(float, None, lo=0.001, hi=10000.0,
                                               required=True,
                                               doc="V, the DC-link voltage during the sag"),
                                 "ramp_s": Param(float, 0.0, lo=0.0, hi=10.0,
                                                 doc="s, linear ramp from the nominal value")},
        _ALL_MODES, "the DC-link voltage sags"),
    FaultKind.STALL: KindSpec(
        FaultClass.MECHANICS, {}, _ALL_MODES, "the rotor is locked"),
    FaultKind.LOAD_IMPULSE: KindSpec(
        FaultClass.MECHANICS, {"torque": Param(float, None, lo=-1000.0, hi=1000.0,
                                               required=True,
                                               doc="N*m added to the load for duration_s")},
        _ALL_MODES, "a load torque impulse"),
}

COMMON_KEYS = ("kind", "start_s", "duration_s")

MAX_ENTRIES = 10_000
"""More scheduled faults than this are refused (a limit against runaway files)."""


def _suggest(word: str, options: list[str] | tuple[str, ...]) -> str:
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


@dataclass(frozen=True, slots=True, kw_only=True)
class FaultEntry:
    """One scheduled fault (times in simulated seconds).

    ====================  ============================================================
    field                 meaning
    ====================  ============================================================
    ``kind``              :class:`FaultKind`
    ``start_s``           simulated time the fault starts, s
    ``duration_s``        how long it lasts, s; ``None`` = to the end of the run
    ``params``            the kind's parameters, sorted ``(name, value)`` pairs
    ``source``            where it came from (config file, fault file, ``--fault``)
    ====================  ============================================================
    """

    kind: FaultKind
    start_s: float
    duration_s: float | None = None
    params: tuple[tuple[str, Any], ...] = ()
    source: str = ""

    def param(self, name: str) -> Any:
        """The value of parameter ``name`` (its default when not given)."""
        for key, value in self.params:
            if key == name:
                return value
        return KINDS[self.kind].params[name].default

    @property
    def end_s(self) -> float:
        """End time, s (+inf when it lasts to the end)."""
        return math.inf if self.duration_s is None else self.start_s + self.duration_s

    def active(self, t: float) -> bool:
        """True when simulated time ``t`` is inside the fault's window."""
        return self.start_s <= t < self.end_s

    @property
    def target(self) -> str:
        """The link target (link kinds), else ''."""
        if self.kind.fault_class is not FaultClass.LINK:
            return ""
        return str(self.param("target"))

    def as_dict(self) -> dict[str, Any]:
        """The entry as echoed in metrics.json and timing.json."""
        out: dict[str, Any] = {"kind": self.kind.value, "start_s": self.start_s,
                               "duration_s": self.duration_s}
        spec = KINDS[self.kind]
        for name in spec.params:
            value = self.param(name)
            if value is not None:
                out[name] = value
        out["source"] = self.source
        return out

    def label(self) -> str:
        """Short human form, the CLI syntax."""
        when = f"{self.start_s:g}" + ("" if self.duration_s is None else f"+{self.duration_s:g}")
        args = ",".join(f"{k}={v}" for k, v in self.params)
        return f"{self.kind.value}@{when}" + (f":{args}" if args else "")


@dataclass(frozen=True, slots=True)
class FaultSchedule:
    """All scheduled faults of a run, in source order."""

    entries: tuple[FaultEntry, ...] = field(default_factory=tuple)

    def __bool__(self) -> bool:
        return bool(self.entries)

    def __len__(self) -> int:
        return len(self.entries)

    def of_class(self, fault_class: FaultClass) -> tuple[FaultEntry, ...]:
        """The entries of one class (link, sensor, ...)."""
        return tuple(e for e in self.entries if e.kind.fault_class is fault_class)

    @property
    def link(self) -> tuple[FaultEntry, ...]:
        """Link faults."""
        return self.of_class(FaultClass.LINK)

    @property
    def physical(self) -> tuple[FaultEntry, ...]:
        """Sensor, power-stage and mechanical faults (the plant's physics)."""
        return tuple(e for e in self.entries if e.kind.fault_class is not FaultClass.LINK)

    def plus(self, more: tuple[FaultEntry, ...] | list[FaultEntry]) -> FaultSchedule:
        """This schedule with ``more`` appended."""
        entries = self.entries + tuple(more)
        if len(entries) > MAX_ENTRIES:
            raise ConfigError(f"fault schedule: {len(entries)} entries > limit {MAX_ENTRIES}")
        return FaultSchedule(entries)

    def as_list(self) -> list[dict[str, Any]]:
        """The echo of the schedule (metrics.json ``fault_schedule``)."""
        return [e.as_dict() for e in self.entries]

    def unsupported(self, mode: Mode) -> list[FaultEntry]:
        """Entries that cannot be injected in ``mode``."""
        return [e for e in self.entries if mode not in KINDS[e.kind].modes]

    def check_mode(self, mode: Mode) -> None:
        """Raise ConfigError naming the first entry ``mode`` cannot inject."""
        bad = self.unsupported(mode)
        if bad:
            e = bad[0]
            modes = ", ".join(m.value for m in KINDS[e.kind].modes)
            raise ConfigError(
                f"{e.source}: fault {e.label()!r} cannot be injected in {mode.value} mode "
                f"(it needs a third node on the bus; supported: {modes})")


def _coerce(value: Any, spec: Param, where: str, name: str) -> Any:
    if spec.kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: {name}: expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{where}: {name}: must be finite, got {value!r}")
    elif spec.kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: {name}: expected an integer, got {value!r}")
    elif spec.kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: {name}: expected a string, got {value!r}")
        if spec.choices is not None and value not in spec.choices:
            raise ConfigError(f"{where}: {name}: must be one of {', '.join(spec.choices)}; "
                              f"got {value!r}{_suggest(value, spec.choices)}")
    if (spec.lo is not None and value < spec.lo) or (spec.hi is not None and value > spec.hi):
        lo = "" if spec.lo is None else f"{spec.lo:g}"
        hi = "" if spec.hi is None else f"{spec.hi:g}"
        raise ConfigError(f"{where}: {name}: must be in {lo}..{hi}, got {value!r}")
    return value


def _time(value: Any, where: str, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where}: {name}: expected a number of seconds, got {value!r}")
    seconds = float(value)
    if not math.isfinite(seconds) or seconds < 0.0:
        raise ConfigError(f"{where}: {name}: must be finite and >= 0, got {value!r}")
    return seconds


def make_entry(data: dict[str, Any], where: str, *, message_names: tuple[str, ...] = ()
               ) -> FaultEntry:
    """Validate one entry (a TOML table or the parsed CLI form) named ``where`` in errors.

    ``message_names`` are the DBC message names allowed as a link ``target``.

    Raises
    ------
    ConfigError
        Unknown kind or parameter, wrong type, out of range, missing required parameter.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a table with kind, start_s, ..., got {data!r}")
    kind_name = data.get("kind")
    if kind_name is None:
        known = ", ".join(k.value for k in FaultKind)
        raise ConfigError(f"{where}: kind: missing (one of {known})")
    names = [k.value for k in FaultKind]
    if not isinstance(kind_name, str) or kind_name not in names:
        hint = _suggest(kind_name, names) if isinstance(kind_name, str) else ""
        raise ConfigError(f"{where}: kind: unknown fault kind {kind_name!r}{hint}; "
                          f"known: {', '.join(names)}")
    kind = FaultKind(kind_name)
    spec = KINDS[kind]
    start = _time(data.get("start_s", 0.0), where, "start_s")
    duration = data.get("duration_s")
    if duration is not None:
        duration = _time(duration, where, "duration_s")
        if duration <= 0.0:
            raise ConfigError(f"{where}: duration_s: must be > 0 (omit it for 'to the end')")
    params: list[tuple[str, Any]] = []
    for key, value in data.items():
        if key in COMMON_KEYS:
            continue
        if key not in spec.params:
            allowed = [*COMMON_KEYS, *spec.params]
            raise ConfigError(f"{where}: unknown parameter {key!r} for {kind.value}"
                              f"{_suggest(key, allowed)}; it takes: {', '.join(allowed)}")
        params.append((key, _coerce(value, spec.params[key], where, key)))
    given = {k for k, _ in params}
    for key, p in spec.params.items():
        if p.required and key not in given:
            raise ConfigError(f"{where}: {kind.value} needs parameter {key!r} ({p.doc})")
    if spec.one_of and len(given & set(spec.one_of)) != 1:
        raise ConfigError(f"{where}: {kind.value} needs exactly one of "
                          f"{' or '.join(spec.one_of)}")
    entry = FaultEntry(kind=kind, start_s=start, duration_s=duration,
                       params=tuple(sorted(params)), source=where)
    if spec.fault_class is FaultClass.LINK:
        target = entry.target
        allowed_targets = (MEASUREMENT_TARGET, COMMAND_TARGET, *message_names)
        if message_names and target not in allowed_targets:
            raise ConfigError(f"{where}: target: unknown target {target!r}"
                              f"{_suggest(target, allowed_targets)}; use measurement, command "
                              "or a DBC message name")
        if kind is FaultKind.SILENCE and target not in (MEASUREMENT_TARGET, COMMAND_TARGET):
            raise ConfigError(f"{where}: target: silence takes measurement (the plant) or "
                              f"command (the firmware), got {target!r}")
    return entry


def parse_entries(items: Any, where: str, *, message_names: tuple[str, ...] = ()
                  ) -> tuple[FaultEntry, ...]:
    """Validate an array of tables (``[[scenario.faults]]`` or ``[[faults]]``)."""
    if not isinstance(items, list):
        raise ConfigError(f"{where}: expected an array of tables [[...faults]], got {items!r}")
    if len(items) > MAX_ENTRIES:
        raise ConfigError(f"{where}: {len(items)} fault entries > limit {MAX_ENTRIES}")
    return tuple(make_entry(item, f"{where}[{i}]", message_names=message_names)
                 for i, item in enumerate(items))


def _cli_value(text: str) -> Any:
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def parse_cli_fault(text: str, *, message_names: tuple[str, ...] = ()) -> FaultEntry:
    """Parse ``KIND@START_S[+DURATION_S][:k=v,...]``.

    Raises
    ------
    ConfigError
        Malformed text or an invalid entry.
    """
    where = f"--fault {text!r}"
    head, _, args = text.partition(":")
    kind, at, when = head.partition("@")
    if not at or not kind or not when:
        raise ConfigError(f"{where}: expected KIND@START_S[+DURATION_S][:k=v,...], "
                          "e.g. drop@0:every=25,target=measurement")
    start_text, plus, duration_text = when.partition("+")
    data: dict[str, Any] = {"kind": kind.strip()}
    try:
        data["start_s"] = float(start_text)
        if plus:
            data["duration_s"] = float(duration_text)
    except ValueError as exc:
        raise ConfigError(f"{where}: start and duration must be seconds, got {when!r}") from exc
    if args:
        for part in args.split(","):
            key, eq, value = part.partition("=")
            if not eq or not key.strip():
                raise ConfigError(f"{where}: parameter {part!r} is not k=v")
            data[key.strip()] = _cli_value(value.strip())
    return make_entry(data, where, message_names=message_names)
