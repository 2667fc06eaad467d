"""The CiA 402 device-control state machine: controlword in, state and statusword out.

Pure logic (no bus, no physics): :func:`next_state` decodes a controlword into a
device-control command and takes the standard's transition table (CiA 402-2, device
control) from :func:`firmware_model.cia402.transition`, the same table the firmware's
drive uses; :func:`statusword` gives the bits a master reads. The device
(:mod:`hil.canopen.device`) applies the side effects of each transition to the axis.

=====  ============================  =====================================================
no.    from -> to                    controlword command
=====  ============================  =====================================================
2      SWITCH ON DISABLED -> READY   shutdown (xxxx x110)
3      READY -> SWITCHED ON          switch on (xxxx x111)
3+4    READY -> OPERATION ENABLED    switch on + enable operation (xxxx 1111)
4      SWITCHED ON -> OP. ENABLED    enable operation (xxxx 1111)
5      OP. ENABLED -> SWITCHED ON    disable operation (xxxx 0111)
6      SWITCHED ON -> READY          shutdown
7      READY -> SWITCH ON DISABLED   disable voltage (xxxx xx0x) or quick stop (xxxx x01x)
8      OP. ENABLED -> READY          shutdown
9      OP. ENABLED -> SW. ON DIS.    disable voltage
10     SWITCHED ON -> SW. ON DIS.    disable voltage or quick stop
11     OP. ENABLED -> QUICK STOP     quick stop (xxxx x01x)
12     QUICK STOP -> SW. ON DIS.     disable voltage, or the quick stop finished (605A 1..3)
13     any -> FAULT REACTION ACTIVE  a fault (not a controlword)
14     FAULT REACTION -> FAULT       the reaction finished (not a controlword)
15     FAULT -> SWITCH ON DISABLED   fault reset: rising edge of bit 7
16     QUICK STOP -> OP. ENABLED     enable operation (605A 5..8 only)
=====  ============================  =====================================================

Examples
--------
>>> s = next_state(State.SWITCH_ON_DISABLED, 0x06, 0x00)
>>> s.name, hex(statusword(s))
('READY_TO_SWITCH_ON', '0x231')
>>> next_state(s, 0x0F, 0x06).name
'OPERATION_ENABLED'
"""

from __future__ import annotations

from firmware_model.cia402 import QUICK_STOP_STAYS, Control, transition
from firmware_model.cia402 import DriveState as State

__all__ = ["QUICK_STOP_STAYS", "RUNNING", "State", "command_of", "next_state", "state_of",
           "statusword"]

STATE_BITS = {State.NOT_READY_TO_SWITCH_ON: 0x00, State.SWITCH_ON_DISABLED: 0x40,
              State.READY_TO_SWITCH_ON: 0x21, State.SWITCHED_ON: 0x23,
              State.OPERATION_ENABLED: 0x27, State.QUICK_STOP_ACTIVE: 0x07,
              State.FAULT_REACTION_ACTIVE: 0x0F, State.FAULT: 0x08}
"""Each state's statusword bits (mask 0x6F)."""


# controlword bits (CiA 402)
CW_SWITCH_ON = 1 << 0
CW_ENABLE_VOLTAGE = 1 << 1
CW_QUICK_STOP = 1 << 2
"""0 = quick stop (active low)."""
CW_ENABLE_OPERATION = 1 << 3
CW_NEW_SET_POINT = 1 << 4
"""Profile position: new set-point; homing: start homing (operation mode specific bit 4)."""
CW_CHANGE_SET_IMMEDIATELY = 1 << 5
CW_RELATIVE = 1 << 6
CW_FAULT_RESET = 1 << 7
CW_HALT = 1 << 8

# statusword bits (CiA 402)
SW_VOLTAGE_ENABLED = 1 << 4
SW_QUICK_STOP = 1 << 5
"""1 = not in quick stop (active low, as the controlword's)."""
SW_WARNING = 1 << 7
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_INTERNAL_LIMIT = 1 << 11
SW_OP_12 = 1 << 12
"""Set-point acknowledge (pp), speed = 0 (pv), homing attained (hm), target ignored
(csp/csv/cst: 1 = the target is followed)."""
SW_OP_13 = 1 << 13
"""Following error (pp, csp), max slippage (pv), homing error (hm)."""

RUNNING = frozenset({State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE,
                     State.FAULT_REACTION_ACTIVE})
"""States in which the power stage may be driven."""


def control_of(cw: int) -> Control:
    """The device-control command a controlword carries (bits 0..3, 7)."""
    if cw & CW_FAULT_RESET:
        return Control.FAULT_RESET
    if not cw & CW_ENABLE_VOLTAGE:
        return Control.DISABLE_VOLTAGE
    if not cw & CW_QUICK_STOP:
        return Control.QUICK_STOP
    if not cw & CW_SWITCH_ON:
        return Control.SHUTDOWN
    if not cw & CW_ENABLE_OPERATION:
        return Control.SWITCH_ON
    return Control.ENABLE_OPERATION


def command_of(cw: int) -> str:
    """The device-control command a controlword carries, by CiA 402's name."""
    return control_of(cw).value


def next_state(state: State, cw: int, previous_cw: int, *,
               quick_stop_option: int = 2) -> State:
    """The state after controlword ``cw`` (previous one ``previous_cw``, for the fault
    reset's rising edge) in ``state``; the same state when the command does nothing there.

    ``quick_stop_option`` (0x605A) decides whether transition 16 (QUICK STOP ACTIVE ->
    OPERATION ENABLED) is allowed. Faults (13, 14) and the end of a quick stop (12 for
    options 1..3) are not controlword transitions: the device makes them.
    """
    control = control_of(cw)
    if control is Control.FAULT_RESET and previous_cw & CW_FAULT_RESET:
        return state  # bit 7 held: only its rising edge resets
    return transition(state, control, quick_stop_option=quick_stop_option)


def statusword(state: State, *, target_reached: bool = False, op12: bool = False,
               op13: bool = False, warning: bool = False, internal_limit: bool = False,
               remote: bool = True) -> int:
    """The statusword of ``state`` with the mode-specific and status bits given.

    Voltage enabled (bit 4) is set whenever the power stage has its DC link (every state
    from READY TO SWITCH ON on, and in FAULT REACTION ACTIVE); quick stop (bit 5) is set
    outside QUICK STOP ACTIVE in the states that have it (the mask 0x6F of the standard).
    """
    word = STATE_BITS[state]
    if state not in (State.NOT_READY_TO_SWITCH_ON, State.SWITCH_ON_DISABLED, State.FAULT):
        word |= SW_VOLTAGE_ENABLED
    if target_reached:
        word |= SW_TARGET_REACHED
    if op12:
        word |= SW_OP_12
    if op13:
        word |= SW_OP_13
    if warning:
        word |= SW_WARNING
    if internal_limit:
        word |= SW_INTERNAL_LIMIT
    if remote:
        word |= SW_REMOTE
    return word


def state_of(word: int) -> State | None:
    """The state a statusword shows (None for a word no state has)."""
    for st in State:
        mask = 0x4F if st in (State.NOT_READY_TO_SWITCH_ON, State.SWITCH_ON_DISABLED,
                              State.FAULT, State.FAULT_REACTION_ACTIVE) else 0x6F
        if word & mask == STATE_BITS[st] & mask:
            return st
    return None
