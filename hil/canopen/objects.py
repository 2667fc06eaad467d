"""The drive's object dictionary: the EDS it is built from, and what the device treats specially.

``dbc/hil_drive.eds`` is the one source (a master imports the same file); it is shipped
inside the package as ``hil/link/data/hil_drive.eds`` only when installed from a wheel, so
:func:`eds_path` looks in the checkout first.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import canopen

if TYPE_CHECKING:
    from canopen.objectdictionary import ObjectDictionary

EDS_NAME = "hil_drive.eds"

DEVICE_TYPE = 0x00020192
"""0x1000: servo drive (type 2) of device profile 402."""

# mode codes of 0x6060 / 0x6061 (CiA 402)
PP, PV, HM, CSP, CSV, CST = 1, 3, 6, 8, 9, 10
MODE_NAMES = {0: "no mode", PP: "profile position", PV: "profile velocity", HM: "homing",
              CSP: "cyclic synchronous position", CSV: "cyclic synchronous velocity",
              CST: "cyclic synchronous torque"}
CYCLIC = (CSP, CSV, CST)
"""The modes whose target is taken at each SYNC."""
SUPPORTED_MODES = (1 << 0) | (1 << 2) | (1 << 5) | (1 << 7) | (1 << 8) | (1 << 9)
"""0x6502: pp, pv, hm, csp, csv, cst."""

HOMING_METHODS = (33, 34, 35, 37)
"""0x6098 values implemented: index pulse negative / positive, current position (35, 37)."""

# EMCY error codes (CiA 301 / CiA 402) and the error register bits they set (0x1001)
EMCY_OVER_CURRENT = 0x2310
EMCY_OVER_VOLTAGE = 0x3210
EMCY_UNDER_VOLTAGE = 0x3220
EMCY_OVER_SPEED = 0x8400
EMCY_FOLLOWING_ERROR = 0x8611
EMCY_HEARTBEAT = 0x8130
EMCY_GENERIC = 0x1000
ERROR_REGISTER = {EMCY_OVER_CURRENT: 0x03, EMCY_OVER_VOLTAGE: 0x05, EMCY_UNDER_VOLTAGE: 0x05,
                  EMCY_OVER_SPEED: 0x01, EMCY_FOLLOWING_ERROR: 0x01, EMCY_HEARTBEAT: 0x11,
                  EMCY_GENERIC: 0x01}
"""0x1001 bits: 0 generic, 1 current, 2 voltage, 4 communication."""

RUNTIME = frozenset({0x1001, 0x603F, 0x6041, 0x6061, 0x6062, 0x6064, 0x606C, 0x6077, 0x60F4,
                     0x6076, 0x1014})
"""Objects whose value the device sets (status, actual values, the rated torque from the
config, the EMCY COB-ID from the node id): every other object reads as its EDS default
until a master writes it."""

PDO_PARAMS = range(0x1400, 0x1C00)
"""PDO communication and mapping objects: writable in PRE-OPERATIONAL only."""

FACTOR_GROUP = (0x608F, 0x6091, 0x6092)
"""Position encoder resolution, gear ratio, feed constant: writable in PRE-OPERATIONAL."""


def eds_path() -> Path:
    """The EDS file: ``dbc/hil_drive.eds`` of the checkout (or the installed copy)."""
    here = Path(__file__).resolve()
    for candidate in (here.parents[2] / "dbc" / EDS_NAME,
                      here.parents[1] / "link" / "data" / EDS_NAME):
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"{EDS_NAME} not found next to the package")


def load_od(node_id: int) -> ObjectDictionary:
    """The object dictionary of the drive as node ``node_id`` (``$NODEID`` resolved)."""
    return canopen.import_od(str(eds_path()), node_id)
