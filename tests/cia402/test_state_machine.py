"""The CiA 402 transition table and statusword of `hil.canopen.cia402`, against the values
the standard (and canopen's BaseNode402 masks) give."""

from __future__ import annotations

import pytest
from canopen.profiles.p402 import State402

from hil.canopen import cia402 as sm

S = sm.State


@pytest.mark.parametrize(("start", "cw", "end"), [
    (S.SWITCH_ON_DISABLED, 0x06, S.READY_TO_SWITCH_ON),      # 2
    (S.READY_TO_SWITCH_ON, 0x07, S.SWITCHED_ON),              # 3
    (S.READY_TO_SWITCH_ON, 0x0F, S.OPERATION_ENABLED),        # 3 + 4
    (S.SWITCHED_ON, 0x0F, S.OPERATION_ENABLED),               # 4
    (S.OPERATION_ENABLED, 0x07, S.SWITCHED_ON),               # 5
    (S.SWITCHED_ON, 0x06, S.READY_TO_SWITCH_ON),              # 6
    (S.READY_TO_SWITCH_ON, 0x00, S.SWITCH_ON_DISABLED),       # 7
    (S.READY_TO_SWITCH_ON, 0x02, S.SWITCH_ON_DISABLED),       # 7 (quick stop)
    (S.OPERATION_ENABLED, 0x06, S.READY_TO_SWITCH_ON),        # 8
    (S.OPERATION_ENABLED, 0x00, S.SWITCH_ON_DISABLED),        # 9
    (S.SWITCHED_ON, 0x00, S.SWITCH_ON_DISABLED),              # 10
    (S.OPERATION_ENABLED, 0x02, S.QUICK_STOP_ACTIVE),         # 11
    (S.QUICK_STOP_ACTIVE, 0x00, S.SWITCH_ON_DISABLED),        # 12
    (S.FAULT, 0x80, S.SWITCH_ON_DISABLED),                    # 15
    (S.SWITCH_ON_DISABLED, 0x07, S.SWITCH_ON_DISABLED),       # no transition
    (S.FAULT, 0x0F, S.FAULT),                                 # only a fault reset
    (S.FAULT_REACTION_ACTIVE, 0x80, S.FAULT_REACTION_ACTIVE), # the device ends it
])
def test_transition_table(start: sm.State, cw: int, end: sm.State) -> None:
    assert sm.next_state(start, cw, 0) is end


def test_transition_16_only_for_the_quick_stop_options_that_stay() -> None:
    assert sm.next_state(S.QUICK_STOP_ACTIVE, 0x0F, 0x02, quick_stop_option=6) is \
        S.OPERATION_ENABLED
    assert sm.next_state(S.QUICK_STOP_ACTIVE, 0x0F, 0x02, quick_stop_option=2) is \
        S.QUICK_STOP_ACTIVE


def test_fault_reset_needs_a_rising_edge() -> None:
    assert sm.next_state(S.FAULT, 0x80, 0x80) is S.FAULT
    assert sm.next_state(S.FAULT, 0x80, 0x00) is S.SWITCH_ON_DISABLED


@pytest.mark.parametrize("state", list(S))
def test_statusword_matches_base_node_402_masks(state: sm.State) -> None:
    mask, value = State402.SW_MASK[state.name.replace("_", " ")]
    word = sm.statusword(state)
    assert word & mask == value
    assert sm.state_of(word) is state
