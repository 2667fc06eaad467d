"""PDOs of a local node, read from its own object dictionary (CiA 301 §7.2.2).

``canopen``'s :class:`~canopen.pdo.PdoMap` is built for a master: it reads a remote node's
mapping by SDO and transmits values cached in the map. A device needs the opposite: its
communication (0x1400.., 0x1800..) and mapping (0x1600.., 0x1A00..) parameters as a master
wrote them into the node's data, TPDO bytes packed from the current object values, RPDO
bytes unpacked into object writes. :func:`read_pdo`, :func:`pack` and :func:`unpack` do
that on a :class:`canopen.LocalNode`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from canopen.objectdictionary import ODVariable
from canopen.sdo.exceptions import SdoAbortedError

if TYPE_CHECKING:
    import canopen

COB_INVALID = 1 << 31
"""COB-ID bit 31: the PDO does not exist (is not valid)."""

ABORT_NO_MAPPING = 0x06040041
"""SDO abort: the object cannot be mapped to the PDO."""
ABORT_PDO_LENGTH = 0x06040042
"""SDO abort: the mapped objects would exceed the PDO length (8 bytes)."""


@dataclass(frozen=True, slots=True)
class Pdo:
    """One PDO as its parameters say: COB-ID, transmission type, timing, mapped objects."""

    number: int
    """1..4."""
    cob_id: int
    valid: bool
    transmission: int
    """0 acyclic synchronous, 1..240 every n-th SYNC, 254/255 event-driven."""
    inhibit_s: float
    event_s: float
    mapping: tuple[tuple[int, int, int], ...]
    """(index, subindex, length in bits) in frame order."""

    @property
    def synchronous(self) -> bool:
        """Transmission types 0..240 act on SYNC."""
        return self.transmission <= 240


def _u(node: canopen.LocalNode, index: int, sub: int) -> int:
    return int.from_bytes(node.get_data(index, sub), "little")


def read_pdo(node: canopen.LocalNode, number: int, *, transmit: bool) -> Pdo:
    """TPDO (``transmit``) or RPDO ``number`` (1..4) from the node's data."""
    comm = (0x1800 if transmit else 0x1400) + number - 1
    mapping_index = (0x1A00 if transmit else 0x1600) + number - 1
    cob = _u(node, comm, 1)
    count = _u(node, mapping_index, 0)
    entries = []
    for sub in range(1, count + 1):
        word = _u(node, mapping_index, sub)
        entries.append((word >> 16, (word >> 8) & 0xFF, word & 0xFF))
    inhibit = _u(node, comm, 3) * 100e-6 if transmit else 0.0
    event = _u(node, comm, 5) * 1e-3 if transmit else 0.0
    return Pdo(number=number, cob_id=cob & 0x7FF, valid=not cob & COB_INVALID,
               transmission=_u(node, comm, 2), inhibit_s=inhibit, event_s=event,
               mapping=tuple(entries))


def check_mapping_entry(node: canopen.LocalNode, word: int) -> None:
    """Refuse (SDO abort 0x06040041) a mapping entry naming no mappable object."""
    if word == 0:
        return
    index, sub, bits = word >> 16, (word >> 8) & 0xFF, word & 0xFF
    od = node.object_dictionary
    try:
        top = od[index]
        obj = top if isinstance(top, ODVariable) else top[sub]
    except KeyError:
        raise SdoAbortedError(ABORT_NO_MAPPING) from None
    if not obj.pdo_mappable or len(obj) != bits:
        raise SdoAbortedError(ABORT_NO_MAPPING)


def check_mapping_length(node: canopen.LocalNode, mapping_index: int, count: int) -> None:
    """Refuse (0x06040042) a number of mapped objects whose bits exceed 64."""
    bits = sum(_u(node, mapping_index, sub) & 0xFF for sub in range(1, count + 1))
    if bits > 64:
        raise SdoAbortedError(ABORT_PDO_LENGTH)
    for sub in range(1, count + 1):
        check_mapping_entry(node, _u(node, mapping_index, sub))


def pack(node: canopen.LocalNode, pdo: Pdo) -> bytes:
    """The TPDO's data: each mapped object's current value, in order (whole bytes)."""
    out = bytearray()
    for index, sub, bits in pdo.mapping:
        out += node.get_data(index, sub)[: bits // 8]
    return bytes(out)


def unpack(pdo: Pdo, data: bytes) -> list[tuple[int, int, bytes]]:
    """The object writes an RPDO's data carries (empty when the frame is too short)."""
    writes = []
    pos = 0
    for index, sub, bits in pdo.mapping:
        size = bits // 8
        if pos + size > len(data):
            return []
        writes.append((index, sub, bytes(data[pos:pos + size])))
        pos += size
    return writes
