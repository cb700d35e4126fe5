"""The calibration wizard: the calibration's steps, one page each, on the connected instrument.

Pages: an introduction (what the rig needs, which instrument, the starting guess, that Cancel keeps the
active calibration); the sphere emptied (``sphere_contents_page``: the virtual stage takes its object out,
an operator says they did); one page per step of ``CalibrationRun.steps()``, each judged against its
tolerances (pass, warn, fail), with the time the calibration has left; a summary that asks for the
object back and saves the file.
A step page runs its step in the window's device queue, so the GUI never waits on the rig. While it runs
the page shows a busy bar and the camera's frames (``on_frame`` -> ``LatestValue`` -> the wizard's display
timer); then the picture the step fitted with its features circled, what it measured, and a plot of its
residuals. Next is enabled once the step succeeded (that is accepting it); Redo runs it again, and the later
steps then go out of date (``calibration_wizard_model``). Finish writes the file in the disk queue and hands
it to ``use_calibration``; a failed write is a dialog naming the file and the wizard stays open. Cancel,
Esc or closing the wizard, at any point, leaves the active calibration as it was and writes nothing.

The wizard is window-modal: the main window takes no input while it is open, so no scan can start on
the instrument it drives. The settings the operator had (exposure, gain, laser, galvo) are put back when
it closes, after a step that may still be running when Cancel was pressed.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from html import escape
from pathlib import Path
from typing import Any

from numpy.typing import NDArray
from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import (
    QDialog,
    QFileDialog,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QMessageBox,
    QPushButton,
    QVBoxLayout,
    QWidget,
    QWizard,
    QWizardPage,
)

from dualstage.instrument.calibration import Calibration, save_calibration
from dualstage.instrument.calibration_procedure import CalibrationRun
from dualstage.instrument.calibration_steps import CalibrationStep, StepResult
from dualstage.instrument.instrument import Instrument
from dualstage.instrument.sphere_contents import PUT_BACK

from ..models.calibration_wizard_model import (
    CalibrationWizardModel,
    DeviceSettings,
    SphereState,
    default_calibration_file,
)
from ..models.latest_value import LatestValue
from .calibration_step_page import QtCalibrationStepPage
from .messages import confirm, show_error
from .sphere_contents_page import QtSphereContentsBox
from .steady_label import steady_label
from .tasks import QtTaskQueue

log = logging.getLogger(__name__)

DISPLAY_INTERVAL_MS = 50  # the live view's rate, as the main window's fisheye monitor
INTRO_ID, EMPTY_ID, SUMMARY_ID = 0, 1, 10_000  # page ids; step k (from 1) is EMPTY_ID + k


class _IntroPage(QWizardPage):
    def __init__(self, instrument_name: str, nominal_source: str) -> None:
        super().__init__()
        self.setObjectName("calibration-intro")
        self.setTitle("Calibrate the instrument")
        self.text = QLabel()
        self.text.setWordWrap(True)
        self.text.setTextFormat(Qt.TextFormat.RichText)
        self.instrument_name, self.nominal_source = instrument_name, nominal_source
        self.ready = False
        layout = QVBoxLayout(self)
        layout.addWidget(self.text)
        layout.addStretch(1)
        self.show_state("<i>Reading the instrument\u2026</i>", [])

    def show_state(self, interlock: str, steps: list[CalibrationStep], camera: str = "") -> None:
        items = "".join(f"<li>{escape(step.title)}</li>" for step in steps) or "<li><i>reading\u2026</i></li>"
        self.text.setText(
            "<p>The wizard measures what scans need to know of this rig, one step per page. Each step "
            "says what to do before you press <b>Run step</b>, shows the camera's frames while it runs, "
            "then the result and its verdict; <b>Next</b> accepts it, <b>Redo step</b> measures again.</p>"
            f"<p><b>Steps:</b></p><ol>{items}</ol>"
            "<p><b>Before you start:</b></p><ul>"
            "<li>Every step needs the sphere empty and closed: the next page takes the object out (or asks "
            "you to), and the last one puts it back.</li>"
            f"<li>The laser interlock must be closed: the steps switch the laser on. Now: {interlock}</li>"
            f"<li>Instrument: <b>{escape(self.instrument_name)}</b>{camera}</li>"
            f"<li>Starting guess: <b>{escape(self.nominal_source)}</b>. It gives what is entered, not "
            "measured (the ports, the object region, the sensor's constants) and the laser frame's first "
            "guess.</li>"
            "</ul><p>Nothing changes until you press <b>Save and use</b> on the last page, which saves the "
            "file and makes it the active calibration. <b>Cancel</b>, at any point, keeps the active "
            "calibration and writes nothing. The exposure, gain, laser and galvo settings are put back when "
            "the wizard closes.</p>"
        )

    def isComplete(self) -> bool:
        return self.ready


class _EmptySpherePage(QWizardPage):
    def __init__(self, wizard: QtCalibrationWizard) -> None:
        super().__init__()
        self.wizard_ = wizard
        self.setObjectName("calibration-empty-sphere")
        self.setTitle("Empty the sphere")
        self.box = QtSphereContentsBox(wizard.instrument.contents, take_out=True, act=wizard.take_object_out)
        layout = QVBoxLayout(self)
        layout.addWidget(self.box)
        layout.addStretch(1)

    def isComplete(self) -> bool:
        model = self.wizard_.model
        return model is not None and model.sphere is SphereState.EMPTY


class _SummaryPage(QWizardPage):
    def __init__(self, wizard: QtCalibrationWizard, default_file: Path) -> None:
        super().__init__()
        self.wizard_ = wizard
        self.setObjectName("calibration-summary")
        self.setTitle("Save the calibration")
        self.lines_label = QLabel()
        self.lines_label.setTextFormat(Qt.TextFormat.PlainText)
        self.lines_label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self.file_edit = QLineEdit(str(default_file))
        self.file_edit.setToolTip("The calibration file to write (.json)")
        self.file_edit.textChanged.connect(lambda _text: self.completeChanged.emit())
        browse = QPushButton("Browse\u2026")
        browse.clicked.connect(self._browse)
        self.note = QLabel(
            "<b>Save and use</b> writes this file and makes it the active calibration (the Scan panel shows "
            "it): the next scans use it, and File > Load calibration can bring it back later. <b>Cancel</b> "
            f"discards these measurements: the active calibration stays {escape(wizard.nominal_source)}."
        )
        self.note.setWordWrap(True)
        self.save_status = steady_label()
        self.put_back = QtSphereContentsBox(
            wizard.instrument.contents, take_out=False, act=wizard.put_object_back
        )
        row = QHBoxLayout()
        row.addWidget(QLabel("File:"))
        row.addWidget(self.file_edit, 1)
        row.addWidget(browse)
        layout = QVBoxLayout(self)
        layout.addWidget(QLabel("<b>What was measured</b>"))
        layout.addWidget(self.lines_label)
        layout.addStretch(1)
        layout.addWidget(self.put_back)
        layout.addLayout(row)
        layout.addWidget(self.note)
        layout.addWidget(self.save_status)

    def initializePage(self) -> None:
        model = self.wizard_.model
        self.lines_label.setText("\n".join(model.summary_lines()) if model else "")

    def path(self) -> Path | None:
        text = self.file_edit.text().strip()
        return Path(text).expanduser() if text else None

    def isComplete(self) -> bool:
        model = self.wizard_.model
        return model is not None and model.can_save and self.path() is not None and not self.wizard_.saving

    def _browse(self) -> None:
        path = self.path()
        name, _ = QFileDialog.getSaveFileName(
            self, "Calibration file", str(path or ""), "Calibration (*.json)"
        )
        if name:
            self.file_edit.setText(name if name.lower().endswith(".json") else f"{name}.json")


class QtCalibrationWizard(QWizard):
    """See the module docstring. ``folder`` is where the file goes by default (created if missing);
    ``use_calibration(path)`` makes a saved file the active calibration; ``saturation_dn`` is the
    camera's (raw DN) for the live view's highlight."""

    def __init__(
        self,
        instrument: Instrument,
        nominal: Calibration,
        *,
        device_tasks: QtTaskQueue,
        disk_tasks: QtTaskQueue,
        instrument_name: str,
        nominal_source: str,
        saturation_dn: float,
        folder: Path,
        use_calibration: Callable[[Path], None],
        parent: QWidget | None = None,
    ) -> None:
        super().__init__(parent)
        self.setObjectName("calibration-wizard")
        self.setWindowTitle(f"Calibrate {instrument_name}")
        self.setWindowModality(Qt.WindowModality.WindowModal)
        self.setOption(QWizard.WizardOption.NoBackButtonOnStartPage)
        self.setButtonText(QWizard.WizardButton.FinishButton, "Save and use")
        self.resize(1150, 820)
        self.instrument, self.nominal = instrument, nominal
        self.device_tasks, self.disk_tasks = device_tasks, disk_tasks
        self.nominal_source, self.saturation_dn = nominal_source, saturation_dn
        self.folder, self.use_calibration = folder, use_calibration
        self.live = LatestValue[tuple[NDArray[Any], float]]()
        camera = instrument.camera
        # on_frame runs in the device thread, where reading the camera's exposure is allowed
        self.run = CalibrationRun(
            instrument, nominal, on_frame=lambda image: self.live.put((image, camera.exposure))
        )
        self.model: CalibrationWizardModel | None = None
        self.pages: dict[str, QtCalibrationStepPage] = {}
        self.saving = False
        self.saved: Path | None = None
        self.closed = False
        self._settings: DeviceSettings | None = None
        self._run_started = (0.0, 0)  # monotonic seconds, live.put_count at the start of the running step
        self._dialogs: list[QMessageBox] = []
        self._moving = False  # the instrument is taking the object out or putting it back
        self._took_out = False  # ... and took it out: a cancel puts it back
        self._sphere_error = ""
        # the step pages get the ids between the intro's and the summary's once the steps are known: the
        # intro is never the last page, so it shows Next (disabled until then), not the summary's button
        self.intro = _IntroPage(instrument_name, nominal_source)
        self.setPage(INTRO_ID, self.intro)
        self.empty_page = _EmptySpherePage(self)
        self.setPage(EMPTY_ID, self.empty_page)
        self.summary = _SummaryPage(self, default_calibration_file(folder))
        self.setPage(SUMMARY_ID, self.summary)
        self.timer = QTimer(self, interval=DISPLAY_INTERVAL_MS)
        self.timer.timeout.connect(self._tick)
        self.device_tasks.submit(self._prepare, self._prepared, self._prepare_failed)

    # --- preparing: the steps and the devices' state are read in the device thread ---------------
    def _prepare(self) -> tuple[tuple[CalibrationStep, ...], bool, tuple[int, int, int], int, bool]:
        camera, contents = self.instrument.camera, self.instrument.contents
        # set here, in the device thread, so that the restore (queued after this) always sees it
        self._settings = DeviceSettings.read(self.instrument)
        holds = contents.holds_object if contents is not None else True
        return (
            self.run.steps(),
            self.instrument.laser.interlock_closed(),
            camera.shape,
            camera.bit_depth,
            holds,
        )

    def _prepared(self, prepared: tuple[Any, ...]) -> None:
        steps, interlock, shape, bits, holds = prepared
        if self.closed:
            return
        self.model = CalibrationWizardModel(steps, instrument=self.intro.instrument_name)
        if not holds:  # the instrument says its sphere is empty: nothing to take out, nothing to put back
            self.model.sphere_emptied(had_object=False)
        for k, step in enumerate(steps, start=1):
            page = QtCalibrationStepPage(self, step, k, len(steps))
            self.pages[step.name] = page
            self.setPage(EMPTY_ID + k, page)
        self.model.subscribe(self._refresh)
        state = "closed" if interlock else "<b style='color:#c62828'>OPEN: close the sphere first</b>"
        camera = f" (camera {shape[1]} x {shape[0]}, {bits} bit)"
        self.intro.show_state(state, list(steps), camera)
        self.intro.ready = True
        self._refresh()
        self.intro.completeChanged.emit()

    def _prepare_failed(self, exc: BaseException) -> None:
        if self.closed:
            return
        self.intro.show_state(
            f"<b style='color:#c62828'>the instrument did not answer: {escape(str(exc))}</b>", []
        )
        self._dialogs.append(show_error(self, "The calibration wizard could not read the instrument", exc))

    # --- the object ---------------------------------------------------------------------------------
    def take_object_out(self) -> None:
        """The empty-sphere page's button: the instrument takes the object out, or the operator says so."""
        self._move_object(out=True)

    def put_object_back(self) -> None:
        """The summary page's button: the instrument puts the object back, or the operator says so."""
        self._move_object(out=False)

    def _move_object(self, *, out: bool) -> None:
        model, contents = self.model, self.instrument.contents
        if model is None or self._moving or model.running is not None:
            return
        if contents is None:  # a rig the software cannot see into: the operator's word
            model.sphere_emptied() if out else model.object_returned()
            log.info(
                "calibration: the operator says %s", "the sphere is empty" if out else "the object is back"
            )
            return
        self._moving, self._sphere_error = True, ""
        self._refresh()

        def move() -> None:  # in the device thread, where the restore (queued after it) reads _took_out
            (contents.take_out if out else contents.put_back)()
            self._took_out = out

        def moved(_: object) -> None:
            self._moving = False
            if self.closed or self.model is None:
                return
            log.info("calibration: %s", "the object is out of the sphere" if out else "the object is back")
            self.model.sphere_emptied() if out else self.model.object_returned()

        def failed(exc: BaseException) -> None:
            self._moving = False
            self._sphere_error = f"the object was not moved: {exc}"
            log.error("calibration: %s", self._sphere_error)
            self._refresh()

        if self.device_tasks.submit(move, moved, failed) is None:
            self._moving = False

    # --- steps ------------------------------------------------------------------------------------
    def black_dn(self) -> float:
        """The black level the live view subtracts: the measured one once the dark step is done."""
        dark = self.model.state("dark").result if self.model and "dark" in self.pages else None
        return float(dark.values["black_level_dn"]) if dark else self.nominal.camera.black_level_dn

    def run_step(self, name: str) -> None:
        """Start (or redo) the step ``name`` in the device queue."""
        assert self.model is not None
        if self.model.why_not_run(name):
            return
        self.model.start(name)
        self.pages[name].begin_run()
        self.live.take()  # a frame of an earlier step is not this step's
        self._run_started = (time.monotonic(), self.live.put_count)
        self.timer.start()
        log.info("calibration: running the %s step", name)
        future = self.device_tasks.submit(
            lambda: self.run.run_step(name),
            lambda r: self._step_done(name, r),
            lambda e: self._step_failed(name, e),
        )
        if future is None:  # the window is closing
            self._step_failed(name, RuntimeError("the application is closing"))

    def seconds_left(self) -> float | None:
        """About how long the calibration's steps not done yet take, s (None before a frame was timed)."""
        if self.model is None:
            return None
        started, count = self._run_started
        running = self.model.running is not None
        return self.model.seconds_left(
            self.run.planned_frames,
            frames_now=self.live.put_count - count if running else 0,
            seconds_now=time.monotonic() - started if running else 0.0,
        )

    def _step_done(self, name: str, result: StepResult) -> None:
        if self.closed or self.model is None:
            return
        self.timer.stop()
        self.live.take()
        started, count = self._run_started
        log.info("calibration: %s: %s", name, "; ".join(result.lines))
        frames, seconds = self.live.put_count - count, time.monotonic() - started
        self.model.succeeded(name, result, frames=frames, seconds=seconds)
        verdict = self.model.state(name).verdict
        for check in verdict.checks if verdict else ():
            log.log(
                logging.WARNING if check.verdict.value != "pass" else logging.INFO,
                "calibration: %s: %s",
                name,
                check.text(),
            )

    def _step_failed(self, name: str, exc: BaseException) -> None:
        if self.closed or self.model is None:
            return
        self.timer.stop()
        last = self.live.take()  # the frame it failed on tells the operator more than the one before
        if last is not None:
            self.pages[name].show_live(last[0], last[1], self.live.put_count - self._run_started[1], 0.0)
        log.error("calibration: the %s step failed: %s", name, exc)
        self.model.failed(name, exc)

    def _tick(self) -> None:
        running = self.model.running if self.model else None
        value = self.live.take()
        if running is None or value is None:
            return
        started, count = self._run_started
        image, exposure = value
        self.pages[running].show_live(
            image, exposure, self.live.put_count - count, time.monotonic() - started, self.seconds_left()
        )

    def _refresh(self) -> None:
        for page in self.pages.values():
            page.refresh()
        model = self.model
        if model is not None:
            self.empty_page.box.show_state(
                model.sphere is not SphereState.OBJECT_IN, busy=self._moving, error=self._sphere_error
            )
            self.summary.put_back.show_state(
                model.sphere is SphereState.OBJECT_BACK or not model.has_object,
                busy=self._moving,
                error=self._sphere_error,
            )
            self.summary.put_back.button.setEnabled(
                self.summary.put_back.button.isEnabled() and model.complete
            )
        self.empty_page.completeChanged.emit()
        self.summary.completeChanged.emit()
        # one thing at a time: while a step runs the operator waits for it (or cancels)
        running = self.model is not None and self.model.running is not None
        self.button(QWizard.WizardButton.BackButton).setEnabled(not running and self.currentId() > 0)

    # --- saving -----------------------------------------------------------------------------------
    def _save(self, *, overwrite: bool) -> None:
        """Write the file in the disk queue; ``_written`` then makes it active and closes the wizard."""
        path, model = self.summary.path(), self.model
        if path is None or model is None or not model.complete or self.saving or self.closed:
            return
        run, folder = self.run, self.folder

        def work() -> str:
            if path.exists() and not overwrite:
                return "exists"
            if path.parent == folder:
                folder.mkdir(parents=True, exist_ok=True)  # the default folder may not exist yet
            save_calibration(run.calibration(source=model.source()), path)
            return "saved"

        self.saving = True
        self.summary.save_status.setText(f"writing {path}\u2026")
        self.summary.completeChanged.emit()
        self.disk_tasks.submit(
            work, lambda outcome: self._written(path, outcome), lambda e: self._save_failed(path, e)
        )

    def _written(self, path: Path, outcome: str) -> None:
        self.saving = False
        if self.closed:  # cancelled while the file was being written: it is not made active
            log.info("calibration: %s was written, but the wizard was cancelled: not made active", path)
            return
        self.summary.completeChanged.emit()
        if outcome == "exists":
            self.summary.save_status.setText("")
            self._dialogs.append(
                confirm(
                    self,
                    "Replace the file?",
                    f"{path} exists already. Replace it?",
                    "The file there is overwritten with this calibration.",
                    yes="Replace",
                    on_yes=lambda: self._save(overwrite=True),
                )
            )
            return
        log.info("calibration: written to %s", path)
        self.saved = path
        self.use_calibration(path)
        self.accept()

    def _save_failed(self, path: Path, exc: BaseException) -> None:
        self.saving = False
        if self.closed:
            log.warning("calibration: %s was not written: %s", path, exc)
            return
        self.summary.save_status.setText("")
        self.summary.completeChanged.emit()
        self._dialogs.append(show_error(self, f"The calibration was not saved to {path}", exc))

    # --- closing ----------------------------------------------------------------------------------
    def done(self, result: int) -> None:
        """Finish (Accepted) first writes the file and closes once it is written; anything else cancels."""
        accepted = result == QDialog.DialogCode.Accepted.value
        if accepted and self.saved is None and self.currentPage() is self.summary:
            self._save(overwrite=False)  # the wizard stays open meanwhile, and if writing fails
            return
        if not self.closed:
            self.closed = True
            self.timer.stop()
            if self.saved is None:
                self.run.cancel()  # a step still running stops at its next frame
                log.info("calibration cancelled: the active calibration is unchanged")
            self.device_tasks.submit(self._restore, None, self._restore_failed)
        super().done(result)

    def _restore(self) -> None:
        if self._settings is not None:  # runs after the step that may still be running
            self._settings.restore(self.instrument)
        contents = self.instrument.contents
        model = self.model
        if contents is not None and self._took_out and not contents.holds_object:
            contents.put_back()  # cancelled with the object out: the instrument is left as it was found
            log.info("calibration: the object is back in the sphere")
        elif (
            contents is None and model is not None and model.sphere is SphereState.EMPTY and model.has_object
        ):
            log.warning("calibration closed with the sphere empty: %s", PUT_BACK)

    def _restore_failed(self, exc: BaseException) -> None:
        log.warning("the device settings from before the calibration were not restored: %s", exc)
