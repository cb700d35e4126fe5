"""The run state's transition table: what may follow what, and that anything else raises."""

from __future__ import annotations

import itertools

import pytest

from dualstage.instrument.engine.states import (
    TRANSITIONS,
    IllegalTransition,
    Reason,
    RunState,
    check_transition,
)


def test_every_state_has_a_row_and_the_table_reaches_every_state_from_idle() -> None:
    assert set(TRANSITIONS) == set(RunState)
    seen, todo = {RunState.IDLE}, [RunState.IDLE]
    while todo:
        for nxt in TRANSITIONS[todo.pop()]:
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    assert seen == set(RunState)


def test_only_the_listed_transitions_pass_and_the_rest_raise_naming_both_states() -> None:
    for old, new in itertools.product(RunState, RunState):
        if new in TRANSITIONS[old]:
            check_transition(old, new)
        else:
            with pytest.raises(IllegalTransition, match=f"{old.value} -> {new.value}"):
                check_transition(old, new)
    # the ones the engine relies on never to happen
    for old, new in [
        (RunState.PAUSED, RunState.DONE),
        (RunState.IDLE, RunState.PAUSED),
        (RunState.STOPPING, RunState.RUNNING),
        (RunState.DONE, RunState.PAUSED),
    ]:
        with pytest.raises(IllegalTransition):
            check_transition(old, new)


def test_active_and_final_split_the_states_and_the_buttons_follow_them() -> None:
    active = {s for s in RunState if s.active}
    assert active == {RunState.RUNNING, RunState.PAUSING, RunState.PAUSED, RunState.STOPPING}
    assert {s for s in RunState if s.final} == set(RunState) - active
    assert {s for s in RunState if s.can_pause} == {RunState.RUNNING, RunState.PAUSED}
    assert {s for s in RunState if s.can_abort} == {RunState.RUNNING, RunState.PAUSING, RunState.PAUSED}
    # a final state starts the next run; nothing final follows a final state directly
    for state in RunState:
        if state.final:
            assert TRANSITIONS[state] == {RunState.RUNNING}


def test_only_failures_are_faults() -> None:
    assert {r for r in Reason if r.fault} == {Reason.DEVICE_FAULT, Reason.WRITE_FAILURE}
