"""What the main window's status bar says about a scan, from its typed state (text for people only)."""

from __future__ import annotations

from pathlib import Path

from dualstage.instrument.engine.states import RunState

#: The dialog a fault pause opens: its title and what the operator should do.
FAULT_TITLE = "The scan paused: a device or the disk failed"
FAULT_TODO = "Fix the cause, then press Resume (F6); or Abort (Shift+F5). Finished blocks are kept."


def running_status(state: RunState, path: Path | str) -> str | None:
    """The status line while a scan into ``path`` is active (None: keep the present line)."""
    return {
        RunState.PAUSED: f"paused: {path} (F6 resumes)",
        RunState.RUNNING: f"scanning into {path}",
        RunState.STOPPING: f"stopping: {path}",
    }.get(state)


def finished_status(state: RunState, path: Path | str | None) -> str:
    """The status line once the scan into ``path`` has ended in the final ``state``."""
    if state is RunState.DONE:
        return f"complete: {path} (next: dualstage process {path})"
    if state is RunState.FAILED:
        return f"failed: {path}"
    return f"aborted: {path} (File > Resume interrupted scan finishes it)"


def fault_detail(message: str) -> str:
    """The engine's pause message without its leading ``paused: `` (the dialog's title says so)."""
    return message.removeprefix("paused: ")
