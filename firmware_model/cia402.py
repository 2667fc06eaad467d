"""The CiA 402 device-control state machine: its states and its transition table.

One table for both drives of the bench: the firmware's :class:`~firmware_model.drive.Drive`
(commanded by the bench's ``DriveControl`` frame) and the CANopen device
(:mod:`hil.canopen.cia402` decodes a controlword into a :class:`Control` and asks
:func:`transition`). Pure logic, no bus.

=====  ============================  ===========================================
no.    from -> to                    device-control command
=====  ============================  ===========================================
2      SWITCH ON DISABLED -> READY   shutdown
3      READY -> SWITCHED ON          switch on
3+4    READY -> OPERATION ENABLED    enable operation (switch on + enable)
4      SWITCHED ON -> OP. ENABLED    enable operation
5      OP. ENABLED -> SWITCHED ON    switch on (= disable operation)
6      SWITCHED ON -> READY          shutdown
7      READY -> SWITCH ON DISABLED   disable voltage or quick stop
8      OP. ENABLED -> READY          shutdown
9      OP. ENABLED -> SW. ON DIS.    disable voltage
10     SWITCHED ON -> SW. ON DIS.    disable voltage or quick stop
11     OP. ENABLED -> QUICK STOP     quick stop
12     QUICK STOP -> SW. ON DIS.     disable voltage, or the quick stop finished
13     any -> FAULT REACTION ACTIVE  a fault (not a command)
14     FAULT REACTION -> FAULT       the reaction finished (not a command)
15     FAULT -> SWITCH ON DISABLED   fault reset
16     QUICK STOP -> OP. ENABLED     enable operation (quick stop option 5..8 only)
=====  ============================  ===========================================

Examples
--------
>>> transition(DriveState.SWITCH_ON_DISABLED, Control.SHUTDOWN).name
'READY_TO_SWITCH_ON'
>>> transition(DriveState.READY_TO_SWITCH_ON, Control.ENABLE_OPERATION).name
'OPERATION_ENABLED'
>>> transition(DriveState.OPERATION_ENABLED, Control.SWITCH_ON).name
'SWITCHED_ON'
"""

from __future__ import annotations

import enum


class DriveState(enum.Enum):
    """The eight CiA 402 states, valued as the firmware heartbeat's ``DriveState`` (3 bits)."""

    NOT_READY_TO_SWITCH_ON = 0
    SWITCH_ON_DISABLED = 1
    READY_TO_SWITCH_ON = 2
    SWITCHED_ON = 3
    OPERATION_ENABLED = 4
    QUICK_STOP_ACTIVE = 5
    FAULT_REACTION_ACTIVE = 6
    FAULT = 7


class Control(enum.Enum):
    """The device-control commands of CiA 402, valued by the standard's names."""

    SHUTDOWN = "shutdown"
    SWITCH_ON = "switch on"
    """Also "disable operation": the same controlword (xxxx 0111)."""
    ENABLE_OPERATION = "enable operation"
    DISABLE_VOLTAGE = "disable voltage"
    QUICK_STOP = "quick stop"
    FAULT_RESET = "fault reset"


QUICK_STOP_STAYS = frozenset({5, 6, 7, 8})
"""Quick stop option codes (0x605A) that stay in QUICK STOP ACTIVE after the stop."""


def transition(state: DriveState, control: Control, *,
               quick_stop_option: int = 2) -> DriveState:
    """The state after ``control`` in ``state`` (the same state when it does nothing there).

    ``quick_stop_option`` (0x605A) decides whether transition 16 is allowed. A fault
    reset is taken as the rising edge the standard asks for (the caller detects edges).
    Faults (13, 14) and the end of a quick stop (12) are not commands: the drive makes them.
    """
    s = DriveState
    if state is s.FAULT:
        return s.SWITCH_ON_DISABLED if control is Control.FAULT_RESET else state  # 15
    if state in (s.NOT_READY_TO_SWITCH_ON, s.FAULT_REACTION_ACTIVE):
        return state
    if control is Control.FAULT_RESET:
        return state  # means nothing outside FAULT
    if control is Control.DISABLE_VOLTAGE:
        return s.SWITCH_ON_DISABLED  # 7, 9, 10, 12
    if control is Control.QUICK_STOP:
        if state is s.OPERATION_ENABLED:
            return s.QUICK_STOP_ACTIVE  # 11
        if state in (s.READY_TO_SWITCH_ON, s.SWITCHED_ON):
            return s.SWITCH_ON_DISABLED  # 7, 10
        return state
    if state is s.QUICK_STOP_ACTIVE:
        if control is Control.ENABLE_OPERATION and quick_stop_option in QUICK_STOP_STAYS:
            return s.OPERATION_ENABLED  # 16
        return state
    if control is Control.SHUTDOWN:
        if state in (s.SWITCH_ON_DISABLED, s.SWITCHED_ON, s.OPERATION_ENABLED):
            return s.READY_TO_SWITCH_ON  # 2, 6, 8
        return state
    if control is Control.SWITCH_ON:
        if state in (s.READY_TO_SWITCH_ON, s.OPERATION_ENABLED):
            return s.SWITCHED_ON  # 3, 5
        return state
    if state in (s.READY_TO_SWITCH_ON, s.SWITCHED_ON):  # enable operation
        return s.OPERATION_ENABLED  # 3+4, 4
    return state
