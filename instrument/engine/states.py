"""The one state type of a run on the engine, its transition table, and the typed reasons of its events.

A run goes ``idle -> running -> (pausing -> paused -> running)* -> done``; ``stopping -> idle`` when it is
aborted (what was written is kept, and it can be resumed), ``failed`` on an error nobody can resume from.
A device fault or a failed write pauses the run directly (``running -> paused``). ``done``, ``idle`` and
``failed`` are final: the next run starts from any of them. Every change of state goes through
``check_transition``; an illegal one raises ``IllegalTransition`` (bluesky's ``fsm.py`` does the same), so
a state that the table does not allow is a bug found at once, not a GUI that shows the wrong buttons.
"""

from __future__ import annotations

from enum import StrEnum


class RunState(StrEnum):
    """Where a run on the engine stands (see the module docstring for the order)."""

    IDLE = "idle"
    RUNNING = "running"
    PAUSING = "pausing"
    PAUSED = "paused"
    STOPPING = "stopping"
    DONE = "done"
    FAILED = "failed"

    @property
    def active(self) -> bool:
        """A run is under way: started and not yet final (the devices are the engine's)."""
        return self in _ACTIVE

    @property
    def final(self) -> bool:
        """The run has ended (done, aborted to idle, or failed); a new one may start."""
        return not self.active

    @property
    def can_pause(self) -> bool:
        """The pause/resume toggle acts: pause a running run, resume a paused one."""
        return self in (RunState.RUNNING, RunState.PAUSED)

    @property
    def can_abort(self) -> bool:
        """An abort acts (not once it is stopping)."""
        return self in (RunState.RUNNING, RunState.PAUSING, RunState.PAUSED)


_ACTIVE = frozenset({RunState.RUNNING, RunState.PAUSING, RunState.PAUSED, RunState.STOPPING})


class Reason(StrEnum):
    """Why a run's state changed, or what an event reports: what code decides on (text is for people)."""

    STARTED = "started"  # a run begins (a new dataset, or one that continues what is on disk)
    RESUMED = "resumed"  # it goes on after a pause
    PROGRESS = "progress"  # a frame was taken (the state did not change)
    PAUSE_REQUESTED = "pause requested"  # the operator asked; it pauses at the next checkpoint
    PAUSED_BY_USER = "paused by the operator"
    DEVICE_FAULT = "device fault"  # paused: a device failed (after its retries); fix it and resume
    WRITE_FAILURE = "write failure"  # paused: the dataset could not be written (disk full?); fix, resume
    ABORT_REQUESTED = "abort requested"  # it stops at the next checkpoint
    ABORTED = "aborted"  # final (idle): what was written is kept; resume to finish
    DONE = "done"  # final: the plan ran to its end
    FAILED = "failed"  # final: an error the run cannot go on from

    @property
    def fault(self) -> bool:
        """The run paused because something failed, not because somebody asked."""
        return self in (Reason.DEVICE_FAULT, Reason.WRITE_FAILURE)


class IllegalTransition(RuntimeError):
    """A change of state that the transition table does not allow (a bug in the engine or its caller)."""


#: Which states may follow each state.
TRANSITIONS: dict[RunState, frozenset[RunState]] = {
    RunState.IDLE: frozenset({RunState.RUNNING}),
    RunState.RUNNING: frozenset(
        {RunState.PAUSING, RunState.PAUSED, RunState.STOPPING, RunState.DONE, RunState.FAILED}
    ),
    # A pause asked for after the plan's last checkpoint: the plan ends before it can pause.
    RunState.PAUSING: frozenset(
        {RunState.RUNNING, RunState.PAUSED, RunState.STOPPING, RunState.DONE, RunState.FAILED}
    ),
    RunState.PAUSED: frozenset({RunState.RUNNING, RunState.STOPPING, RunState.FAILED}),
    # An abort asked for after the last checkpoint: the plan ends (done) before it can stop.
    RunState.STOPPING: frozenset({RunState.IDLE, RunState.DONE, RunState.FAILED}),
    RunState.DONE: frozenset({RunState.RUNNING}),
    RunState.FAILED: frozenset({RunState.RUNNING}),
}


def check_transition(old: RunState, new: RunState) -> None:
    """Raise ``IllegalTransition`` unless ``new`` may follow ``old``."""
    if new not in TRANSITIONS[old]:
        allowed = ", ".join(sorted(s.value for s in TRANSITIONS[old])) or "nothing"
        raise IllegalTransition(f"run state {old.value} -> {new.value}: only {allowed} may follow it")
