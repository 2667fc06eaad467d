"""Which SDO (and RPDO) writes the virtual drive refuses, with the CiA 301 abort codes.

Access types are the object dictionary's (``canopen``'s SDO server answers them); what
depends on the device's state and values is here, called before a value is stored: PDO
parameters and the factor group only in PRE-OPERATIONAL, PDO mappings that fit and map
mappable objects, factor-group values the encoder has, SYNC periods of whole control
periods under ``--sync-clock``, modes and homing methods that are implemented.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from canopen.objectdictionary import ODVariable
from canopen.sdo.exceptions import SdoAbortedError

from hil.canopen import objects as ob
from hil.canopen.pdo import check_mapping_entry, check_mapping_length

if TYPE_CHECKING:
    import canopen

ABORT_STATE = 0x08000022
"""SDO abort: not possible in the present device state (PDO / unit objects in OPERATIONAL)."""
ABORT_RANGE = 0x06090030
"""SDO abort: value range exceeded."""


def _current(node: canopen.LocalNode, index: int, sub: int) -> int:
    obj = node.object_dictionary[index]
    var = obj if isinstance(obj, ODVariable) else obj[sub]
    assert isinstance(var, ODVariable)
    return int(var.decode_raw(node.get_data(index, sub)))


def check_write(node: canopen.LocalNode, index: int, sub: int, data: bytes, *,
                counts: int, period: float | None) -> None:
    """Raise :class:`SdoAbortedError` when ``data`` may not be written to ``index:sub``.

    ``counts`` = encoder increments per revolution (0x608F:1 must match it);
    ``period`` = the control period under ``--sync-clock`` (0x1006 must be a whole
    number of them), None otherwise.
    """
    value = int.from_bytes(data, "little", signed=False) if len(data) <= 4 else 0
    operational = node.nmt.state == "OPERATIONAL"
    if index in ob.PDO_PARAMS:
        if operational:
            raise SdoAbortedError(ABORT_STATE)
        if 0x1600 <= index < 0x1800 or 0x1A00 <= index < 0x1C00:
            if sub == 0:
                _check_length(node, index, data, value)
            else:
                check_mapping_entry(node, value)
    if index in ob.FACTOR_GROUP:
        if operational:
            raise SdoAbortedError(ABORT_STATE)
        if value == 0:
            raise SdoAbortedError(ABORT_RANGE)
        if index == 0x608F and sub == 1 and value != counts * _current(node, 0x608F, 2):
            raise SdoAbortedError(ABORT_RANGE)  # the encoder has what it has
    if index == 0x1006 and period is not None and value:
        steps = value * 1e-6 / period
        if abs(steps - round(steps)) > 1e-6:
            raise SdoAbortedError(ABORT_RANGE)  # --sync-clock: whole control periods
    if index == 0x6060 and (data[0] not in ob.MODE_NAMES and data[0] != 0):
        raise SdoAbortedError(ABORT_RANGE)
    if index == 0x6098 and data[0] not in ob.HOMING_METHODS:
        raise SdoAbortedError(ABORT_RANGE)


def _check_length(node: canopen.LocalNode, index: int, data: bytes, value: int) -> None:
    """A mapping's new number of entries: checked with it in place, then put back."""
    store = node.data_store.setdefault(index, {})
    old = store.get(0)
    store[0] = bytes(data)
    try:
        check_mapping_length(node, index, value)
    finally:
        if old is None:
            del store[0]
        else:
            store[0] = old
