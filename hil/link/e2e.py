"""AUTOSAR end-to-end protection, profiles 5 and 2, as the DBC comments define them.

Profile 5: CRC-16/AUTOSAR (CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection) over
payload bytes 2..n-1, then the DataID low byte and high byte; CRC stored little endian in
bytes 0-1, 8-bit counter in byte 2. Profile 2: CRC-8/AUTOSAR (poly 0x2F, init 0xFF,
xor-out 0xFF) over payload bytes 1..n-1, then one DataID byte taken from a 16-entry list
indexed by the 4-bit counter in the low nibble of byte 1; CRC stored in byte 0.

The results are bit-identical to :func:`cantools.autosar.end_to_end.compute_profile5_crc`
and ``compute_profile2_crc`` (the tests check it); the byte tables are derived from
``crccheck`` once per :class:`E2eProfile5` / :class:`E2eProfile2` instance so the per-frame
cost is a table walk (~0.6 µs) instead of ~5 µs through the helpers.

The E2E key
-----------
The bench folds a 16-bit **E2E key** into every DataID (:func:`keyed_data_id`,
:func:`keyed_data_ids`): Profile 5 DataID = CAN id XOR key, Profile 2 DataID list entry =
((CAN id + counter) + key) mod 256. Key 0 is the DBC exactly as its comments define it
(what a physical device implementing the DBC as written sends). ``hil bench`` draws a key
per run, so frames recorded in another run fail their E2E check in this one:

- A different key is always detected. The CRCs are linear over GF(2): for two inputs of
  the same length, ``crc(a) XOR crc(b)`` is the CRC register's response to ``a XOR b``
  with a zero initial value, and a nonzero difference confined to the last one or two
  bytes fed (the DataID bytes come last) always changes a CRC-16 / CRC-8: the register
  is a bijection of its last 16 (8) input bits, so no nonzero difference of at most 16
  (8) bits is a multiple of the generator polynomial. A frame protected under key A
  therefore never checks under key B != A (Profile 5: any two different 16-bit keys;
  Profile 2: keys whose low bytes differ, since only ``key mod 256`` enters the sum).
- Two runs share a key with probability 2^-16 (Profile 2 frames: 2^-8, their DataID is
  one byte); then, and only then, does a replay of one into the other pass E2E, and the
  counter window (:mod:`hil.link.sequence`) is what remains.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import crccheck.crc  # type: ignore[import-untyped]

E2E_KEY_MAX = 0xFFFF
"""Largest E2E key (16 bits)."""


def check_e2e_key(key: object) -> int:
    """``key`` if it is an E2E key 0..65535, else ValueError."""
    if isinstance(key, bool) or not isinstance(key, int) or not 0 <= key <= E2E_KEY_MAX:
        raise ValueError(f"E2E key must be an integer 0..{E2E_KEY_MAX}, got {key!r}")
    return key


def keyed_data_id(can_id: int, key: int = 0) -> int:
    """Profile 5 DataID of a frame: its CAN id XOR the 16-bit E2E key.

    >>> keyed_data_id(0x021), hex(keyed_data_id(0x021, 0xBEEF))
    (33, '0xbece')
    """
    return (can_id ^ check_e2e_key(key)) & 0xFFFF


def keyed_data_ids(can_id: int, key: int = 0) -> tuple[int, ...]:
    """Profile 2 DataID list of a frame: ((CAN id + counter) + key) mod 256, counter 0..15.

    >>> keyed_data_ids(0x023)[:3], keyed_data_ids(0x023, 0x0101)[:3]
    ((35, 36, 37), (36, 37, 38))
    """
    check_e2e_key(key)
    return tuple((can_id + c + key) % 256 for c in range(16))


def _crc16_table() -> tuple[int, ...]:
    # T[i] = CRC-16/AUTOSAR register after feeding byte i into a zero register.
    return tuple(int(crccheck.crc.Crc16Autosar.calc(bytes([i]), initvalue=0)) for i in range(256))


def _crc8_table() -> tuple[int, ...]:
    # CRC-8/AUTOSAR xors its output with 0xFF: undo it to get the raw register update.
    return tuple(
        int(crccheck.crc.Crc8Autosar.calc(bytes([i]), initvalue=0)) ^ 0xFF for i in range(256)
    )


@dataclass(frozen=True, slots=True)
class E2eProfile5:
    """Profile 5 protection with one 16-bit DataID.

    Parameters
    ----------
    data_id : int
        16-bit DataID (this DBC: the frame's CAN identifier).

    Examples
    --------
    >>> p = E2eProfile5(0x021)
    >>> frame = p.protect(bytes(8))
    >>> p.check(frame)
    True
    """

    data_id: int
    _table: tuple[int, ...] = field(default_factory=_crc16_table, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not 0 <= self.data_id <= 0xFFFF:
            raise ValueError(f"profile 5 DataID must be 0..65535, got {self.data_id!r}")

    def crc(self, payload: bytes | bytearray) -> int:
        """CRC-16 of ``payload`` (bytes 0-1 are ignored) and the DataID."""
        table = self._table
        crc = 0xFFFF
        for byte in payload[2:]:
            crc = ((crc << 8) & 0xFF00) ^ table[(crc >> 8) ^ byte]
        crc = ((crc << 8) & 0xFF00) ^ table[(crc >> 8) ^ (self.data_id & 0xFF)]
        return ((crc << 8) & 0xFF00) ^ table[(crc >> 8) ^ (self.data_id >> 8)]

    def protect(self, payload: bytes | bytearray) -> bytes:
        """Return ``payload`` with its CRC written into bytes 0-1 (little endian)."""
        crc = self.crc(payload)
        return bytes((crc & 0xFF, crc >> 8)) + bytes(payload[2:])

    def check(self, payload: bytes | bytearray) -> bool:
        """True when bytes 0-1 hold the CRC of the rest."""
        return len(payload) >= 4 and self.crc(payload) == payload[0] | (payload[1] << 8)

    @staticmethod
    def counter(payload: bytes | bytearray) -> int:
        """The 8-bit counter (byte 2)."""
        return payload[2]


@dataclass(frozen=True, slots=True)
class E2eProfile2:
    """Profile 2 protection with a DataIDList of 16 bytes, one per counter value.

    Parameters
    ----------
    data_ids : tuple[int, ...]
        16 DataIDs 0..255 (this DBC: ``(CAN ID + counter) mod 256``).

    Examples
    --------
    >>> p = E2eProfile2(tuple((0x023 + c) % 256 for c in range(16)))
    >>> p.check(p.protect(bytes([0, 3, 0, 0])))
    True
    """

    data_ids: tuple[int, ...]
    _table: tuple[int, ...] = field(default_factory=_crc8_table, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.data_ids) != 16 or not all(0 <= d <= 0xFF for d in self.data_ids):
            raise ValueError("profile 2 needs 16 DataIDs in 0..255")

    def crc(self, payload: bytes | bytearray) -> int:
        """CRC-8 of ``payload[1:]`` and the DataID selected by its counter."""
        table = self._table
        crc = 0xFF
        for byte in payload[1:]:
            crc = table[crc ^ byte]
        crc = table[crc ^ self.data_ids[payload[1] & 0x0F]]
        return crc ^ 0xFF

    def protect(self, payload: bytes | bytearray) -> bytes:
        """Return ``payload`` with its CRC written into byte 0."""
        return bytes((self.crc(payload),)) + bytes(payload[1:])

    def check(self, payload: bytes | bytearray) -> bool:
        """True when byte 0 holds the CRC of the rest."""
        return len(payload) >= 2 and self.crc(payload) == payload[0]

    @staticmethod
    def counter(payload: bytes | bytearray) -> int:
        """The 4-bit counter (low nibble of byte 1)."""
        return payload[1] & 0x0F
