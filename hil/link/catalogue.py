"""The DBC's message catalogue (:class:`Catalogue`): messages, identifiers, E2E profiles,
the sensor layout and the signals' scales for one node id, loaded and compiled once.

What is per sender (the transmit counters) and the encoding and decoding are the
:class:`~hil.link.codec.Codec`'s.
"""

from __future__ import annotations

import hashlib
import importlib.resources
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cantools
import cantools.database
import cantools.database.errors

from hil.errors import ConfigError
from hil.link.e2e import (
    E2eProfile2,
    E2eProfile5,
    check_e2e_key,
    keyed_data_id,
    keyed_data_ids,
)

if TYPE_CHECKING:
    from collections.abc import Mapping

    from hil.config import BenchConfig
    from hil.link.codec import Codec

logger = logging.getLogger(__name__)

DBC_NODE_ID = 1
"""The node id the DBC file itself is written for."""
NODE_ID_SHIFT = 5
"""CAN ID = node_id << NODE_ID_SHIFT | cmd (ODrive style)."""
CMD_MASK = (1 << NODE_ID_SHIFT) - 1
MAX_NODE_ID = (1 << (11 - NODE_ID_SHIFT)) - 1

MEASUREMENT = "Measurement"
GATE_COMMAND = "GateCommand"
PWM_COMMAND = "PwmCommand"
BENCH_CONTROL = "BenchControl"
PLANT_HEARTBEAT = "PlantHeartbeat"
FIRMWARE_HEARTBEAT = "FirmwareHeartbeat"
TELEMETRY_POSITION = "FirmwareTelemetryPosition"
TELEMETRY_SPEED = "FirmwareTelemetrySpeed"
TELEMETRY_STEP = "FirmwareTelemetryStep"
TRUTH_POSITION = "PlantTruthPosition"
TRUTH_CURRENT = "PlantTruthCurrent"


def default_dbc_path() -> Path:
    """Locate ``hil_pmsm.dbc``: package data ``hil/link/data`` first, then ``<repo>/dbc``.

    Raises
    ------
    ConfigError
        If neither exists.
    """
    resource = importlib.resources.files("hil.link").joinpath("data/hil_pmsm.dbc")
    if resource.is_file():
        return Path(str(resource))
    repo = Path(__file__).resolve().parents[2] / "dbc" / "hil_pmsm.dbc"
    if repo.is_file():
        return repo
    raise ConfigError(f"cannot find hil_pmsm.dbc (looked in package data and {repo})")


def load_dbc(dbc_path: str | Path | None = None) -> tuple[Path, cantools.database.can.Database]:
    """(path, database) of ``dbc_path`` (default :func:`default_dbc_path`), loaded strictly.

    Raises
    ------
    ConfigError
        The file cannot be read, is no valid DBC, or holds no CAN database.

    Examples
    --------
    >>> path, db = load_dbc()
    >>> path.name, db.get_message_by_name("Measurement").frame_id
    ('hil_pmsm.dbc', 33)
    """
    path = Path(dbc_path) if dbc_path is not None else default_dbc_path()
    try:
        db = cantools.database.load_file(str(path), database_format="dbc", strict=True)
    except (OSError, cantools.database.errors.Error) as exc:
        raise ConfigError(f"cannot load DBC {path}: {exc}") from exc
    if not isinstance(db, cantools.database.can.Database):
        raise ConfigError(f"{path} is not a CAN database")
    logger.info("DBC %s loaded and compiled", path)
    return path, db


def layout_hash(db: cantools.database.can.Database) -> int:
    """16-bit hash of the frame and signal layout (what the heartbeats carry as DbcHash).

    Comments and attributes do not change it; any identifier, length, bit position, size,
    signedness, type or scaling does.
    """
    parts: list[str] = []
    for msg in sorted(db.messages, key=lambda m: m.frame_id):
        parts.append(f"{msg.name}:{msg.frame_id}:{msg.length}")
        for sig in sorted(msg.signals, key=lambda s: s.start):
            parts.append(
                f" {sig.name},{sig.start},{sig.length},{sig.byte_order},{sig.is_signed},"
                f"{sig.is_float},{sig.scale!r},{sig.offset!r}"
            )
    digest = hashlib.sha256("\n".join(parts).encode()).digest()
    return int.from_bytes(digest[-2:], "big")


@dataclass(frozen=True, slots=True)
class Scaled:
    """Raw limits and scale of one integer signal (offset 0 throughout the DBC)."""

    scale: float
    raw_min: int
    raw_max: int

    def to_raw(self, value: float) -> int:
        """The raw code of ``value``, clamped to the signal's range."""
        raw = round(value / self.scale)
        return self.raw_min if raw < self.raw_min else min(raw, self.raw_max)


def scaled(msg: Any, name: str, *, reserve_min: bool = False) -> Scaled:
    """Signal ``name`` of message ``msg``: its scale and raw range (``reserve_min``: the
    lowest code is kept for "not available")."""
    sig = msg.get_signal_by_name(name)
    lo, hi = (
        (-(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1)
        if sig.is_signed
        else (
            0,
            (1 << sig.length) - 1,
        )
    )
    return Scaled(float(sig.scale), lo + 1 if reserve_min else lo, hi)


@dataclass(frozen=True, slots=True)
class SensorLayout:
    """The sensor codes the DBC's Measurement carries (the single source of truth).

    ============== ==== ==============================================
    adc_bits       -    width of the signed ADC code (``I_a``, ``I_b``)
    adc_lsb        A    current per ADC code (the signals' scale)
    adc_code_min   -    lowest code (-2**(adc_bits-1))
    adc_code_max   -    highest code (2**(adc_bits-1) - 1)
    encoder_counts -    encoder counts per turn (2**width of ``Encoder``)
    ============== ==== ==============================================
    """

    adc_bits: int
    adc_lsb: float
    adc_code_min: int
    adc_code_max: int
    encoder_counts: int


def check_sensors_fit(config: BenchConfig, codec: Codec | Catalogue) -> None:
    """Refuse (ConfigError, exit 2) a ``[sensors]`` model the DBC's Measurement cannot carry.

    The offline twin would quantise with the config's ADC and encoder while the bus carries
    the DBC's codes: the two must be the same model, so a mismatch is an error naming both.

    Examples
    --------
    >>> from hil.config import BenchConfig
    >>> check_sensors_fit(BenchConfig.from_toml("bench_configs/paper_foc.toml"), Catalogue())
    """
    s, d = config.sensors, codec.sensor_layout
    where = f"{config.path or config.name}: [sensors]"
    dbc = f"the DBC {codec.dbc_path.name}"
    problems = []
    if s.adc_bits != d.adc_bits:
        problems.append(f"adc_bits = {s.adc_bits}, but {dbc} has Measurement.I_a/I_b as "
                        f"{d.adc_bits}-bit codes")
    if not math.isclose(s.adc_lsb, d.adc_lsb, rel_tol=1e-9, abs_tol=0.0):
        problems.append(f"adc_lsb = {s.adc_lsb!r} A, but {dbc} scales Measurement.I_a/I_b by "
                        f"{d.adc_lsb!r} A per code")
    if s.encoder_counts != d.encoder_counts:
        problems.append(f"encoder_counts = {s.encoder_counts}, but {dbc} has Measurement."
                        f"Encoder for {d.encoder_counts} counts per turn")
    if problems:
        raise ConfigError(f"{where} does not fit the bus: " + "; ".join(problems)
                          + " (change the config, or the DBC and every node with it)")


class Catalogue:
    """The DBC's message catalogue for one node id: the compiled messages, their
    identifiers, lengths and E2E profiles, the sensor layout and every scaled signal's
    scale (each read from the message that carries it). Immutable once built: the
    :class:`~hil.link.codec.Codec` of a process and any sibling with its own transmit
    counters (:meth:`Codec.sibling <hil.link.codec.Codec.sibling>`) share one.

    Parameters
    ----------
    dbc_path : str or Path, optional
        The DBC; default :func:`default_dbc_path`.
    node_id : int
        Axis node id 0..63 (default 1); identifiers become ``node_id << 5 | cmd``.
    e2e_key : int
        The run's 16-bit E2E key folded into every DataID (:mod:`hil.link.e2e`); 0 (the
        default) is the DBC as its comments define it.

    Raises
    ------
    ConfigError
        Bad node id or E2E key, unreadable DBC, or a DBC whose identifiers are not for
        node 1 or that lacks a message or signal the bench uses.

    Examples
    --------
    >>> cat = Catalogue(node_id=2)
    >>> hex(cat.frame_ids[MEASUREMENT]), cat.sensor_layout.adc_lsb
    ('0x41', 0.03125)
    """

    def __init__(self, dbc_path: str | Path | None = None, *, node_id: int = 1,
                 e2e_key: int = 0) -> None:
        if not 0 <= node_id <= MAX_NODE_ID:
            raise ConfigError(f"node_id must be 0..{MAX_NODE_ID}, got {node_id!r}")
        try:
            self.e2e_key = check_e2e_key(e2e_key)
        except ValueError as exc:
            raise ConfigError(str(exc)) from exc
        path, db = load_dbc(dbc_path)
        self.dbc_path = path
        self.node_id = node_id
        self.database = db
        self.layout_hash = layout_hash(db)
        self.messages: Mapping[str, Any] = {}
        """cantools message of each name (the DBC's node-1 definition)."""
        msgs: dict[str, Any] = {}
        ids: dict[str, int] = {}
        for msg in db.messages:
            if msg.is_extended_frame or msg.frame_id >> NODE_ID_SHIFT != DBC_NODE_ID:
                raise ConfigError(
                    f"{path}: message {msg.name} has id {msg.frame_id:#x}, not a node-"
                    f"{DBC_NODE_ID} standard id"
                )
            msgs[msg.name] = msg
            ids[msg.name] = (node_id << NODE_ID_SHIFT) | (msg.frame_id & CMD_MASK)
        self.messages = msgs
        self.frame_ids: Mapping[str, int] = ids
        self.names: Mapping[int, str] = {fid: name for name, fid in ids.items()}
        self.lengths: Mapping[str, int] = {m.name: int(m.length) for m in db.messages}
        try:
            self._init_layout()
        except KeyError as exc:
            raise ConfigError(f"{path}: missing message or signal {exc}") from exc

    def _init_layout(self) -> None:
        m, ids, key = self.messages, self.frame_ids, self.e2e_key
        self.e2e: Mapping[str, E2eProfile5 | E2eProfile2] = {
            **{name: E2eProfile5(keyed_data_id(ids[name], key))
               for name in (MEASUREMENT, GATE_COMMAND, BENCH_CONTROL, PLANT_HEARTBEAT,
                            FIRMWARE_HEARTBEAT)},
            PWM_COMMAND: E2eProfile2(keyed_data_ids(ids[PWM_COMMAND], key)),
        }
        """The E2E profile of each protected message, keyed by :attr:`e2e_key`."""
        meas = m[MEASUREMENT]
        adc = scaled(meas, "I_a")
        if scaled(meas, "I_b") != adc:
            raise ConfigError(f"{self.dbc_path}: Measurement.I_a and I_b differ in layout")
        enc = meas.get_signal_by_name("Encoder")
        self.sensor_layout = SensorLayout(
            adc_bits=int(meas.get_signal_by_name("I_a").length), adc_lsb=adc.scale,
            adc_code_min=adc.raw_min, adc_code_max=adc.raw_max,
            encoder_counts=1 << int(enc.length))
        tspd, xpos, xcur = m[TELEMETRY_SPEED], m[TRUTH_POSITION], m[TRUTH_CURRENT]
        self.scales: Mapping[tuple[str, str], Scaled] = {
            (msg.name, name): scaled(msg, name, reserve_min=reserve)
            for msg, name, reserve in (
                (tspd, "OmegaRef", False), (tspd, "OmegaHat", False),
                (tspd, "TLoadHat", True), (tspd, "AlphaRef", False),
                (m[TELEMETRY_STEP], "ComputeTime", False),
                (xpos, "Omega", False), (xpos, "TLoad", True),
                (xcur, "I_d", False), (xcur, "I_q", False),
                (m[PLANT_HEARTBEAT], "Uptime", False),
                (m[FIRMWARE_HEARTBEAT], "Uptime", False))}
        """(message, signal) -> :class:`Scaled`, each signal's own (the DBC may give two
        signals of one unit different scales)."""

    def scale(self, message: str, signal: str) -> Scaled:
        """The :class:`Scaled` of ``signal`` in ``message``."""
        return self.scales[message, signal]
