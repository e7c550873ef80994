"""Pins the CiA 402 power state machine both sides of the bus use (vsa_arm_hw.cia402).

Statusword patterns decode to their state whatever the flag bits; the
controlword of each command decodes back to it (fault reset only on a rising
bit 7); the transition table holds the numbered CiA 402 transitions, holds and
illegal commands; and the master's ``command_towards`` reaches every goal from
every state through legal steps only (it never resets a fault unasked).
"""

import itertools

import pytest

from vsa_arm_hw import cia402 as ds
from vsa_arm_hw.cia402 import Command as C, Goal, State as S

FLAGS = (ds.SW_WARNING | ds.SW_REMOTE | ds.SW_TARGET_REACHED | ds.SW_INTERNAL_LIMIT
         | ds.SW_FOLLOWING_ERROR | 1 << 8 | 1 << 12 | 1 << 14 | 1 << 15)


@pytest.mark.parametrize('word, state', [
    (0x0000, S.NOT_READY_TO_SWITCH_ON), (0x0040, S.SWITCH_ON_DISABLED),
    (0x0021, S.READY_TO_SWITCH_ON), (0x0023, S.SWITCHED_ON), (0x0027, S.OPERATION_ENABLED),
    (0x0007, S.QUICK_STOP_ACTIVE), (0x000F, S.FAULT_REACTION_ACTIVE), (0x0008, S.FAULT),
    (0x0237, S.OPERATION_ENABLED),     # + voltage enabled + remote (a typical drive)
    (0x0250, S.SWITCH_ON_DISABLED),
])
def test_statusword_patterns(word, state):
    assert ds.decode_statusword(word) is state
    assert ds.decode_statusword(word | FLAGS) is state


def test_statusword_round_trip_with_flags():
    for state in S:
        for flags in itertools.product((False, True), repeat=4):
            w, t, i, f = flags
            word = ds.encode_statusword(state, warning=w, target_reached=t, internal_limit=i,
                                        following_error=f)
            assert ds.decode_statusword(word) is state
            assert bool(word & ds.SW_INTERNAL_LIMIT) == i
            assert bool(word & ds.SW_FOLLOWING_ERROR) == f
    # quick stop bit is active low: cleared only while quick stop is active
    assert not ds.encode_statusword(S.QUICK_STOP_ACTIVE) & ds.SW_QUICK_STOP
    assert ds.encode_statusword(S.OPERATION_ENABLED) & ds.SW_QUICK_STOP


def test_a_pattern_of_no_state_decodes_to_none():
    assert ds.decode_statusword(0x0029) is None     # ready + fault bits, no state has it


def test_controlwords_decode_to_their_commands():
    assert ds.CONTROLWORD_OF[C.SHUTDOWN] == 0x06
    assert ds.CONTROLWORD_OF[C.ENABLE_OPERATION] == 0x0F
    for command, word in ds.CONTROLWORD_OF.items():
        assert ds.decode_controlword(word, previous=0) is command
    # the low bits alone decide, whatever the others (halt, reserved) say
    assert ds.decode_controlword(0x010B) is C.QUICK_STOP
    assert ds.decode_controlword(0x0001) is C.DISABLE_VOLTAGE


def test_fault_reset_needs_a_rising_edge():
    assert ds.decode_controlword(0x80, previous=0x00) is C.FAULT_RESET
    assert ds.decode_controlword(0x80, previous=0x80) is C.DISABLE_VOLTAGE
    assert ds.decode_controlword(0x8F, previous=0x0F) is C.FAULT_RESET


def test_enable_path_and_quick_stop_transitions():
    state = S.SWITCH_ON_DISABLED
    numbers = []
    for command in (C.SHUTDOWN, C.SWITCH_ON, C.ENABLE_OPERATION, C.QUICK_STOP,
                    C.ENABLE_OPERATION, C.DISABLE_VOLTAGE):
        state, number = ds.transition(state, command)
        numbers.append(number)
    assert numbers == [2, 3, 4, 11, 16, 9]
    assert state is S.SWITCH_ON_DISABLED
    assert ds.transition(S.FAULT, C.FAULT_RESET) == (S.SWITCH_ON_DISABLED, 15)
    assert ds.transition(S.QUICK_STOP_ACTIVE, C.DISABLE_VOLTAGE) == (S.SWITCH_ON_DISABLED, 12)


def test_holds_and_illegal_commands():
    assert ds.transition(S.OPERATION_ENABLED, C.ENABLE_OPERATION) == (S.OPERATION_ENABLED, 0)
    assert ds.transition(S.QUICK_STOP_ACTIVE, C.QUICK_STOP) == (S.QUICK_STOP_ACTIVE, 0)
    assert ds.transition(S.FAULT, C.ENABLE_OPERATION) == (S.FAULT, 0)       # ignored in fault
    assert ds.transition(S.SWITCH_ON_DISABLED, C.ENABLE_OPERATION) is None
    assert ds.transition(S.SWITCH_ON_DISABLED, C.SWITCH_ON) is None
    assert ds.transition(S.QUICK_STOP_ACTIVE, C.SHUTDOWN) is None
    # transition 16 exists only where the quick stop holds (option codes 5-8)
    assert ds.transition(S.QUICK_STOP_ACTIVE, C.ENABLE_OPERATION,
                         quick_stop_option=ds.QUICK_STOP_THEN_DISABLE) is None


def _drive_to(state, goal, steps=8):
    """Apply command_towards like a drive would; returns the states visited."""
    seen, word = [state], 0
    for _ in range(steps):
        new = ds.command_towards(state, goal, word)
        step = ds.transition(state, ds.decode_controlword(new, word))
        assert step is not None, f'{goal}: illegal {new:#06x} in {state}'
        state, word = step[0], new
        seen.append(state)
    return seen


@pytest.mark.parametrize('start', [s for s in S if s not in (S.FAULT_REACTION_ACTIVE,
                                                             S.NOT_READY_TO_SWITCH_ON)])
def test_command_towards_reaches_each_goal_through_legal_steps(start):
    enabled = _drive_to(start, Goal.ENABLED)
    if start is S.FAULT:
        assert set(enabled) == {S.FAULT}                     # never reset unasked
    else:
        assert enabled[-1] is S.OPERATION_ENABLED
        assert enabled.index(S.OPERATION_ENABLED) <= 3
    halted = _drive_to(start, Goal.HALTED)
    assert S.OPERATION_ENABLED not in halted[1:]
    assert halted[1] in (S.QUICK_STOP_ACTIVE, S.SWITCH_ON_DISABLED, S.FAULT)
    reset = _drive_to(start, Goal.RESET)
    assert reset[-1] in (S.SWITCH_ON_DISABLED, S.QUICK_STOP_ACTIVE)


def test_fault_reset_alternates_to_make_edges():
    words = []
    word = 0x02
    for _ in range(4):
        word = ds.command_towards(S.FAULT, Goal.RESET, word)
        words.append(word)
    assert words == [0x80, 0x02, 0x80, 0x02]


def test_emcy_text():
    assert ds.emcy_text(ds.EMCY_FOLLOWING_ERROR) == 'following error'
    assert ds.emcy_text(0x4310) == 'temperature'
    assert ds.emcy_text(0x2220) == 'current'
