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
"""

from __future__ import annotations

from dataclasses import dataclass, field

import crccheck.crc  # type: ignore[import-untyped]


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
