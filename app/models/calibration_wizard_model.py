"""The calibration wizard's state, without Qt: which steps there are, which succeeded, what each found.

One ``StepState`` per ``CalibrationStep`` of the run, in the run's order (``CalibrationRun.steps()``: the
wizard never assumes a fixed list). A step is *done* (accepted: the wizard goes on) once it succeeded, and
may be run again (redo) at any time while nothing else runs. The steps feed each other (each uses what the
earlier ones measured), so running a step again puts every later step that has a result or an error *out
of date*: it has to be run again before the calibration can be saved. The calibration is complete when
every step is done. Listeners (``subscribe``) are called after every change; the view redraws from here.

A result is judged against its step's tolerances (``calibration_steps.judge``): pass and warn are done
(a warning says which figure is off), a fail is a failed step with the figure named. Every step needs the
sphere empty: none runs until the operator has taken the object out (``sphere``, confirmed on the
wizard's first page, which on an instrument with ``SphereContents`` does it), and the calibration is saved
once the object is back. The time left is the planned frames of the steps not done at
the seconds per frame this wizard has measured (``seconds_left``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from dualstage.instrument.calibration_steps import (
    CalibrationStep,
    StepResult,
    StepVerdict,
    Verdict,
    judge,
)
from dualstage.instrument.errors import DeviceError
from dualstage.instrument.instrument import Instrument


class StepStatus(StrEnum):
    NOT_RUN = "not run yet"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"
    STALE = "out of date"


class SphereState(StrEnum):
    """Where the object is, as far as the wizard knows: in the sphere at the start, out for the steps,
    back for the scans."""

    OBJECT_IN = "the object is in the sphere"
    EMPTY = "the sphere is empty"
    OBJECT_BACK = "the object is back in the sphere"


@dataclass
class StepState:
    """One step's state. ``result`` is the newest success (kept, shown greyed, when out of date);
    ``error`` and ``todo`` say why the newest run failed and what the operator can do; ``runs`` counts
    the runs started."""

    step: CalibrationStep
    status: StepStatus = StepStatus.NOT_RUN
    result: StepResult | None = None
    error: str = ""
    todo: str = ""
    stale_because: str = ""
    runs: int = 0
    verdict: StepVerdict | None = None  # the newest result's, also of a result that failed its tolerances


def failure_text(exc: BaseException) -> tuple[str, str]:
    """``(reason, what to do)`` for a step that raised ``exc``; the steps' ValueErrors already name the
    cause in the rig (an object left in the sphere, the laser power)."""
    if isinstance(exc, ValueError):
        return str(exc), "Correct what the message names on the rig, then press Redo."
    if isinstance(exc, DeviceError):
        return str(exc), (
            "Check that the device is powered and its cable is connected (the Instrument panel shows each "
            "device's state), then press Redo."
        )
    return f"{type(exc).__name__}: {exc}", (
        "This is a fault of the software, not of the rig: the log panel has the details. Press Redo to try "
        "again, or Cancel (the active calibration stays as it was)."
    )


class CalibrationWizardModel:
    """See the module docstring. ``steps`` in the order they run; ``instrument`` names the rig for the
    calibration file's ``source``."""

    def __init__(self, steps: Sequence[CalibrationStep], *, instrument: str) -> None:
        if not steps:
            raise ValueError("a calibration needs at least one step")
        self.steps = tuple(steps)
        self.instrument = instrument
        self._states = {step.name: StepState(step) for step in self.steps}
        self._listeners: list[Callable[[], None]] = []
        self.sphere = SphereState.OBJECT_IN
        self.has_object = True  # False: there is nothing to put back (an empty scene)
        self.frames_taken = 0  # by the steps that finished, for the seconds per frame
        self.seconds_taken = 0.0

    # --- reading ----------------------------------------------------------------------------------
    def state(self, name: str) -> StepState:
        try:
            return self._states[name]
        except KeyError:
            raise ValueError(f"calibration step {name!r}: not one of {', '.join(self._states)}") from None

    def index(self, name: str) -> int:
        """0-based position of the step ``name``."""
        return self.steps.index(self.state(name).step)

    @property
    def running(self) -> str | None:
        """The step that runs now, or None."""
        return next((n for n, s in self._states.items() if s.status is StepStatus.RUNNING), None)

    @property
    def complete(self) -> bool:
        """Every step succeeded and none is out of date: the calibration can be saved."""
        return all(s.status is StepStatus.DONE for s in self._states.values())

    def why_not_run(self, name: str) -> str:
        """Why the step ``name`` cannot be started now ("" when it can)."""
        running = self.running
        if running is not None:
            return f"the {self.state(running).step.title} step is running"
        if self.sphere is SphereState.OBJECT_IN:
            return "take the object out of the sphere and close it first (the page before the steps)"
        if self.sphere is SphereState.OBJECT_BACK:
            return "the object is back in the sphere: take it out again first (the page before the steps)"
        for step in self.steps[: self.index(name)]:
            if self._states[step.name].status is not StepStatus.DONE:
                return f"the {step.title} step must succeed first"
        return ""

    def summary_lines(self) -> list[str]:
        """Every step's title and what it measured (its result's lines), one entry per line."""
        lines = []
        for k, step in enumerate(self.steps, start=1):
            state = self._states[step.name]
            judged = state.verdict is not None and state.verdict.checks and state.status is StepStatus.DONE
            verdict = f" ({state.verdict.verdict.value})" if judged and state.verdict else ""
            lines.append(f"{k}. {step.title}: {state.status.value}{verdict}")
            if state.result is not None and state.status is StepStatus.DONE:
                lines.extend(f"    {line}" for line in state.result.lines)
                if state.verdict is not None:
                    lines.extend(f"    {check.text()}" for check in state.verdict.checks)
        return lines

    @property
    def can_save(self) -> bool:
        """Complete, and the object back in the sphere (if there is one): the scans that follow need it."""
        return self.complete and (self.sphere is SphereState.OBJECT_BACK or not self.has_object)

    def seconds_left(
        self, planned: Callable[[str], int], *, frames_now: int = 0, seconds_now: float = 0.0
    ) -> float | None:
        """About how long the steps not done yet take, s: ``planned(name)`` frames each (less the running
        step's ``frames_now``) at the seconds per frame measured so far (finished steps and the running
        one's ``seconds_now``); None before any frame was timed."""
        frames, seconds = self.frames_taken + frames_now, self.seconds_taken + seconds_now
        if frames == 0 or seconds <= 0.0:
            return None
        left = 0
        for step in self.steps:
            state = self._states[step.name]
            if state.status is StepStatus.RUNNING:
                left += max(planned(step.name) - frames_now, 0)
            elif state.status is not StepStatus.DONE:
                left += planned(step.name)
        return left * seconds / frames

    def sphere_emptied(self, *, had_object: bool = True) -> None:
        """The object is out of the sphere (the operator said so, or the instrument did it); with
        ``had_object`` False there was none (nothing to put back afterwards)."""
        self.sphere, self.has_object = SphereState.EMPTY, had_object
        self._changed()

    def object_returned(self) -> None:
        """The object is back in the sphere after the steps."""
        self.sphere = SphereState.OBJECT_BACK
        self._changed()

    def source(self) -> str:
        """What the saved file's ``source`` field says about where it came from."""
        return f"calibration wizard on {self.instrument}"

    # --- changes ----------------------------------------------------------------------------------
    def subscribe(self, listener: Callable[[], None]) -> None:
        self._listeners.append(listener)

    def _changed(self) -> None:
        for listener in self._listeners:
            listener()

    def start(self, name: str) -> None:
        """The step ``name`` starts (again); every later step with a result or an error goes out of date."""
        why = self.why_not_run(name)
        if why:
            raise RuntimeError(f"the {self.state(name).step.title} step cannot run now: {why}")
        state = self._states[name]
        state.status, state.error, state.todo, state.stale_because = StepStatus.RUNNING, "", "", ""
        state.runs += 1
        for step in self.steps[self.index(name) + 1 :]:
            later = self._states[step.name]
            if later.status in (StepStatus.DONE, StepStatus.FAILED, StepStatus.STALE):
                later.status = StepStatus.STALE
                later.stale_because = state.step.title
        self._changed()

    def succeeded(self, name: str, result: StepResult, *, frames: int = 0, seconds: float = 0.0) -> None:
        """The step ``name`` measured ``result`` from ``frames`` frames in ``seconds`` s; it is done unless
        a figure fails its tolerance (then it failed, the figure named, and its result is kept to show)."""
        state = self._running_state(name)
        self.frames_taken += frames
        self.seconds_taken += seconds
        state.verdict = judge(result)
        state.result = result
        if state.verdict.verdict is Verdict.FAIL:
            state.status = StepStatus.FAILED
            state.error = f"a figure is outside its tolerance: {state.verdict.failures()}"
            state.todo = (
                "Check the rig as the step's instructions say (the sphere empty and closed, the laser "
                "on the wall), then press Redo."
            )
        else:
            state.status = StepStatus.DONE
        self._changed()

    def failed(self, name: str, exc: BaseException) -> None:
        state = self._running_state(name)
        state.status = StepStatus.FAILED
        state.error, state.todo = failure_text(exc)
        self._changed()

    def _running_state(self, name: str) -> StepState:
        state = self.state(name)
        if state.status is not StepStatus.RUNNING:
            raise RuntimeError(f"the {state.step.title} step is not running ({state.status.value})")
        return state


@dataclass(frozen=True)
class DeviceSettings:
    """What the operator had set before the wizard (seconds, gain, watts, command units): the steps
    change all of it, and the wizard puts it back when it closes. Read and restore in the device thread."""

    exposure_s: float
    gain: float
    laser_enabled: bool
    laser_power_w: float
    position: tuple[int, int]

    @classmethod
    def read(cls, instrument: Instrument) -> DeviceSettings:
        camera, laser = instrument.camera, instrument.laser
        x, y = instrument.galvo.position()
        return cls(camera.exposure, camera.gain, laser.enabled, laser.power, (int(x), int(y)))

    def restore(self, instrument: Instrument) -> None:
        """Put the settings back; the laser is switched off first and on (if it was) last."""
        camera, laser, galvo = instrument.camera, instrument.laser, instrument.galvo
        if not self.laser_enabled:
            laser.set_enabled(False)
        laser.set_power(self.laser_power_w)
        galvo.move(*self.position)
        galvo.wait_settled()
        camera.set_exposure(self.exposure_s)
        camera.set_gain(self.gain)
        if self.laser_enabled:
            laser.set_enabled(True)


# --- what a result page shows -----------------------------------------------------------------------


@dataclass(frozen=True)
class ResidualSummary:
    """The finite residuals of a step and where they sit: ``index`` (K,) int and ``values`` (K,) in the
    step's unit (NaN entries, e.g. a ring with no pixel, are left out); ``rms`` and ``max_abs`` over them."""

    index: NDArray[np.int64]
    values: NDArray[np.float64]
    rms: float
    max_abs: float

    def text(self) -> str:
        return f"{len(self.values)} residuals: rms {_short(self.rms)}, largest {_short(self.max_abs)}"


def residual_summary(residuals: NDArray[np.float64] | None) -> ResidualSummary | None:
    """The finite part of ``residuals`` (K,), or None when the step has none (or none is finite)."""
    if residuals is None:
        return None
    values = np.asarray(residuals, dtype=np.float64).ravel()
    finite = np.isfinite(values)
    if not finite.any():
        return None
    kept = values[finite]
    return ResidualSummary(
        index=np.flatnonzero(finite).astype(np.int64),
        values=kept,
        rms=float(np.sqrt(np.mean(kept**2))),
        max_abs=float(np.max(np.abs(kept))),
    )


def fitted_circle(result: StepResult) -> tuple[float, float, float] | None:
    """``(row, col, radius)``, pixels, of a circle the step fitted (the fisheye's image circle), else None."""
    values = result.values
    if all(key in values for key in ("cx", "cy", "radius")):
        return float(values["cy"]), float(values["cx"]), float(values["radius"])
    return None


def default_calibration_file(
    folder: Path, *, now: time.struct_time | None = None, exists: Callable[[Path], bool] = Path.exists
) -> Path:
    """``folder/calibration-YYYYMMDD-HHMM.json`` at ``now`` (local time), with ``-2``, ``-3``, ... added
    when that name is taken (two calibrations in one minute)."""
    stem = time.strftime("calibration-%Y%m%d-%H%M", now or time.localtime())
    candidate = folder / f"{stem}.json"
    k = 2
    while exists(candidate):
        candidate = folder / f"{stem}-{k}.json"
        k += 1
    return candidate


def _short(value: float) -> str:
    return f"{value:.3g}" if math.isfinite(value) else "-"
