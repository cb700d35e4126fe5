"""Why a scan cannot start from the window now, in the words of the dialog that says so (Qt-free)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Refusal:
    """A dialog's ``title``, the ``reason`` (what is missing) and what to do (``todo``; "" for none)."""

    title: str
    reason: str
    todo: str = ""


def why_not_start(
    *,
    connected: bool,
    plan_problems: list[str] | None,
    has_output: bool,
    has_calibration: bool,
    wizard_open: bool,
    object_out: bool = False,
) -> Refusal | None:
    """The first thing that stops a scan (None: it can start). ``plan_problems``: None for a valid plan,
    else the editor's problems (the first is shown); ``object_out``: the instrument took its object out
    of the sphere (for a calibration) and has not put it back."""
    title = "The scan did not start"
    if not connected:
        return Refusal(
            title,
            "no instrument is connected",
            "Choose the plugins in the Instrument panel and press Connect (Ctrl+K).",
        )
    if plan_problems is not None:
        return Refusal(
            "The scan did not start: the plan has problems",
            plan_problems[0] if plan_problems else "invalid",
            "Correct the fields marked in red in the Scan panel.",
        )
    if not has_output:
        return Refusal(title, "no output directory", "Give the new dataset's directory.")
    if not has_calibration:
        return Refusal(
            title, "no calibration is active", "Load a calibration file (File > Load calibration)."
        )
    if wizard_open:
        return Refusal(
            title,
            "the calibration wizard is using the instrument",
            "Finish or cancel the calibration wizard first.",
        )
    if object_out:
        return Refusal(
            title,
            "the object is out of the sphere: the scan would record the empty sphere",
            "Put it back first: Instrument > Put the object back.",
        )
    return None
