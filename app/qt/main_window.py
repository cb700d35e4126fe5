"""The operator's main window: the fisheye monitor in the middle, the panels and monitors in docks.

It wires the views to the models: the instrument panel to the ``DeviceSession`` (device queue), the scan
panel to the ``QtScanController``, and two timers to the monitors. The display timer takes the newest frame
(``LatestValue``) at the display rate; the record timer redraws the bounce-light plots and the progress
image a few times a second, only when the record changed. Nothing here waits on hardware or disk.
"""

from __future__ import annotations

import gc
import logging
from pathlib import Path

import numpy as np
from PySide6.QtCore import QSettings, Qt, QTimer
from PySide6.QtGui import QAction, QCloseEvent, QKeySequence
from PySide6.QtWidgets import (
    QDockWidget,
    QFileDialog,
    QLabel,
    QMainWindow,
    QMessageBox,
    QScrollArea,
    QWidget,
)

from dualstage.instrument.calibration import Calibration, load_calibration
from dualstage.instrument.dataset_info import field_state
from dualstage.instrument.engine.events import RunEvent
from dualstage.instrument.engine.states import Reason, RunState
from dualstage.instrument.registry import PluginRegistry
from dualstage.instrument.scan_plan import plan_from_dict
from dualstage.instrument.scan_setup import free_bytes
from dualstage.instrument.sphere_contents import object_out

from ..models.device_session import ConnectedInstrument, DeviceSession, InstrumentChoice
from ..models.display_schedule import DISPLAY_INTERVAL_MS, DisplaySchedule
from ..models.fisheye_overlay import overlay_rgba
from ..models.processing_job import DatasetReadiness
from ..models.scan_session import ScanSession
from ..models.scan_start import why_not_start
from ..models.scan_status import (
    FAULT_TITLE,
    FAULT_TODO,
    fault_detail,
    finished_status,
    processed_status,
    running_status,
)
from ..models.shortcuts import SHORTCUTS
from ..models.window_settings import MonitorSettings, WindowSettings
from .bounce_monitor import QtBounceMonitor
from .calibration_wizard import QtCalibrationWizard
from .elided_label import QtElidedLabel
from .fisheye_monitor import QtFisheyeMonitor
from .instrument_panel import QtInstrumentPanel
from .log_panel import QtLogPanel
from .messages import confirm, show_error
from .preview_window import QtPreviewWindow
from .process_dialog import QtProcessDialog
from .progress_image import QtProgressImage
from .scan_controller import QtScanController
from .scan_monitors import QtScanMonitors
from .scan_panel import QtScanPanel, default_dataset_path
from .tasks import QtTaskQueue
from .verify_dialog import QtVerifier
from .wheel_guard import guard_wheel

log = logging.getLogger(__name__)

DISK_INTERVAL_MS = 10_000


class QtMainWindow(QMainWindow):
    """See the module docstring. ``settings`` persists the layout and the operator's choices."""

    def __init__(self, settings: QSettings, registry: PluginRegistry | None = None) -> None:
        super().__init__()
        self.setWindowTitle("dualstage")
        self.settings = settings
        self.device_tasks = QtTaskQueue("devices", self)
        self.disk_tasks = QtTaskQueue("disk", self)
        self.verifier = QtVerifier(self, self.disk_tasks)
        self.devices = DeviceSession(registry or PluginRegistry())
        self.calibration: Calibration | None = None
        self.calibration_file: Path | None = None
        self.calibration_source = ""  # what the scan panel says the active calibration is
        self.calibration_wizard: QtCalibrationWizard | None = None  # while it is open
        self.relight_windows: list[QtPreviewWindow] = []
        self.process_dialogs: dict[Path, QtProcessDialog] = {}
        self.finished_dataset: Path | None = None  # the last scan's, once it finished complete
        self.session: ScanSession | None = None
        self.finished_event: RunEvent | None = None  # the last scan's end, once the window has shown it
        self.schedule = DisplaySchedule()
        self._close_after_scan = False
        self._dialogs: list[QMessageBox] = []

        self.fisheye = QtFisheyeMonitor()
        self.instrument_panel = QtInstrumentPanel(self.devices, self.device_tasks)
        self.scan_panel = QtScanPanel(disk_tasks=self.disk_tasks)
        self.editor = self.scan_panel.editor
        self.bounce = QtBounceMonitor()
        self.progress_image = QtProgressImage()
        self.monitors = QtScanMonitors(self.bounce, self.progress_image, self.disk_tasks)
        self.log_panel = QtLogPanel()
        self.controller = QtScanController(self.devices, self.device_tasks, self)
        self.setCentralWidget(self.fisheye)
        self.docks = {
            "instrument": self._dock(
                "Instrument", self._scrolled(self.instrument_panel), Qt.DockWidgetArea.LeftDockWidgetArea
            ),
            "scan": self._dock("Scan", self._scrolled(self.scan_panel), Qt.DockWidgetArea.LeftDockWidgetArea),
            "progress": self._dock(
                "Scan progress image", self.progress_image, Qt.DockWidgetArea.RightDockWidgetArea
            ),
            # scrolled: its plots keep a readable size, and the window still fits a small screen
            "bounce": self._dock(
                "Bounce light", self._scrolled(self.bounce, 0), Qt.DockWidgetArea.RightDockWidgetArea
            ),
            "log": self._dock("Log", self.log_panel, Qt.DockWidgetArea.BottomDockWidgetArea),
        }
        self.tabifyDockWidget(self.docks["instrument"], self.docks["scan"])
        self.docks["instrument"].raise_()
        self.resizeDocks([self.docks["log"]], [110], Qt.Orientation.Vertical)  # the monitors get the room
        self.resizeDocks([self.docks["bounce"]], [440], Qt.Orientation.Horizontal)
        self.resizeDocks([self.docks["progress"], self.docks["bounce"]], [300, 520], Qt.Orientation.Vertical)
        self._status_widgets()
        self._actions()
        self._wire()
        self._timers()
        self._restore()
        self._update_scan_actions(None)
        guard_wheel(self.instrument_panel)
        guard_wheel(self.scan_panel)
        # A full garbage collection walks every object the libraries made at import (60-70 ms here, with
        # the GIL held, whichever thread triggers it): an event-loop stall in the middle of a scan. Objects
        # alive now live as long as the window, so they are moved out of the collector's sight.
        gc.collect()
        gc.freeze()

    # --- construction -----------------------------------------------------------------------------
    def _dock(self, title: str, widget: QWidget, area: Qt.DockWidgetArea) -> QDockWidget:
        dock = QDockWidget(title, self)
        dock.setObjectName(f"dock-{title.lower().replace(' ', '-')}")
        dock.setWidget(widget)
        self.addDockWidget(area, dock)
        return dock

    @staticmethod
    def _scrolled(widget: QWidget, minimum_width: int = 400) -> QScrollArea:
        area = QScrollArea()
        area.setWidget(widget)
        area.setWidgetResizable(True)
        area.setMinimumWidth(minimum_width)
        return area

    def _status_widgets(self) -> None:
        self.instrument_status = QLabel("no instrument")
        self.device_status = QLabel(self.instrument_panel.state_summary())
        self.scan_status = QtElidedLabel("no scan")  # paths: shortened in the middle, whole in the tooltip
        self.disk_status = QtElidedLabel("disk: -", minimum_width=240)
        bar = self.statusBar()
        bar.addWidget(self.instrument_status)
        bar.addWidget(self.device_status)
        bar.addWidget(self.scan_status, 1)
        bar.addPermanentWidget(self.disk_status)

    def _actions(self) -> None:
        def action(menu: str, key: str, slot: object) -> QAction:
            text, shortcut, tip = SHORTCUTS[key]
            act = QAction(text, self)
            act.setObjectName(f"action-{key}")
            if shortcut:
                act.setShortcut(QKeySequence(shortcut))
            act.setStatusTip(tip)
            act.triggered.connect(slot)
            menus[menu].addAction(act)
            self.addAction(act)
            return act

        menus = {
            name: self.menuBar().addMenu(name) for name in ("&File", "&Instrument", "&Scan", "&View", "&Help")
        }
        self.actions_by_key = {
            "load_plan": action("&File", "load_plan", self.editor.ask_load),
            "save_plan": action("&File", "save_plan", self.editor.ask_save),
            "load_calibration": action("&File", "load_calibration", self.scan_panel.ask_calibration_file),
            "resume_dataset": action("&File", "resume_dataset", self.scan_panel.ask_resume_dataset),
            "process_scan": action("&File", "process_scan", self.process_finished_scan),
            "process": action("&File", "process", self.choose_dataset_to_process),
            "relight": action("&File", "relight", self.choose_dataset_to_relight),
            "verify": action("&File", "verify", self.choose_dataset_to_verify),
            "quit": action("&File", "quit", self.close),
            "connect": action("&Instrument", "connect", self.instrument_panel.toggle_connection),
            "calibrate": action("&Instrument", "calibrate", self.open_calibration_wizard),
            "sphere_object": action("&Instrument", "sphere_object", self.move_sphere_object),
            "start": action("&Scan", "start", self.start_scan),
            "pause": action("&Scan", "pause", self.toggle_pause),
            "abort": action("&Scan", "abort", self.request_abort),
            "reset_layout": action("&View", "reset_layout", self.reset_layout),
            "shortcuts": action("&Help", "shortcuts", self.show_shortcuts),
        }
        for dock in self.docks.values():
            menus["&View"].addAction(dock.toggleViewAction())
        self.actions_by_key["process_scan"].setEnabled(False)  # until a scan has finished complete

    def _wire(self) -> None:
        self.instrument_panel.instrument_changed.connect(self._instrument_changed)
        self.instrument_panel.states_changed.connect(self.device_status.setText)
        self.instrument_panel.contents_changed.connect(self._update_calibrate_action)
        self.scan_panel.start_requested.connect(self.start_scan)
        self.scan_panel.pause_requested.connect(self.controller.pause)
        self.scan_panel.resume_requested.connect(self.controller.resume)
        self.scan_panel.abort_requested.connect(self.request_abort)
        self.scan_panel.resume_dataset_requested.connect(self.resume_dataset)
        self.scan_panel.calibration_file_requested.connect(self.use_calibration)
        self.controller.started.connect(self._scan_started)
        self.controller.state_changed.connect(self._scan_state)
        self.controller.finished.connect(self._scan_finished)
        self.controller.failed_to_start.connect(self._not_started)
        self.controller.instrument_adopted.connect(self.instrument_panel.show_connected)
        self.fisheye.direction_picked.connect(self.monitors.pick_direction)
        self.progress_image.mode_changed.connect(self.monitors.set_mode)

    def _timers(self) -> None:
        self.display_timer, self.disk_timer = QTimer(self), QTimer(self)
        for timer, interval, tick in (
            (self.display_timer, DISPLAY_INTERVAL_MS, self._display_tick),
            (self.disk_timer, DISK_INTERVAL_MS, self._check_disk),
        ):
            timer.setInterval(interval)
            timer.timeout.connect(tick)
            timer.start()

    # --- settings ---------------------------------------------------------------------------------
    def _restore(self) -> None:
        s = self.settings
        geometry, state = s.value("window/geometry"), s.value("window/state")
        if geometry is not None:
            self.restoreGeometry(geometry)
        else:  # a first start: large, but never larger than the screen
            screen = self.screen().availableGeometry()
            self.resize(min(1500, screen.width()), min(920, screen.height()))
        if state is not None:
            self.restoreState(state)
        saved = WindowSettings.read(s.value)
        self.instrument_panel.set_choice(InstrumentChoice.from_settings(saved.instrument_choice))
        if saved.plan is not None:
            try:
                self.editor.set_plan(plan_from_dict(saved.plan, source="saved settings"))
            except ValueError as exc:
                log.warning("the saved plan is not valid any more (%s): using the default plan", exc)
        options = vars(saved.monitors)
        self.fisheye.set_display_options(options)
        self.progress_image.set_display_options(options)
        self.scan_panel.set_output_path(default_dataset_path(saved.scan_folder))
        if saved.calibration_file is not None:
            self.use_calibration(saved.calibration_file, quiet=True)
        self._check_disk()

    def window_settings(self) -> WindowSettings:
        """The operator's present choices, as they are saved."""
        plan, out = self.editor.plan(), self.scan_panel.output_path()
        saved = WindowSettings.read(self.settings.value)
        options = {**self.fisheye.display_options(), **self.progress_image.display_options()}
        return WindowSettings(
            instrument_choice=self.instrument_panel.choice().to_settings(),
            plan=plan.to_dict() if plan is not None else None,  # an invalid plan leaves the saved one
            scan_folder=out.parent if out is not None else saved.scan_folder,
            calibration_file=self.calibration_file,
            monitors=MonitorSettings.from_options(options),
        )

    def save_settings(self) -> None:
        s = self.settings
        s.setValue("window/geometry", self.saveGeometry())
        s.setValue("window/state", self.saveState())
        for key, value in self.window_settings().values().items():
            s.setValue(key, value)
        s.sync()

    def reset_layout(self) -> None:
        for area, names in (
            (Qt.DockWidgetArea.LeftDockWidgetArea, ("instrument", "scan")),
            (Qt.DockWidgetArea.RightDockWidgetArea, ("progress", "bounce")),
            (Qt.DockWidgetArea.BottomDockWidgetArea, ("log",)),
        ):
            for name in names:
                self.docks[name].setFloating(False)
                self.docks[name].show()
                self.addDockWidget(area, self.docks[name])
        self.tabifyDockWidget(self.docks["instrument"], self.docks["scan"])

    # --- instrument and calibration ---------------------------------------------------------------
    def _instrument_changed(self, connected: ConnectedInstrument | None) -> None:
        self.scan_panel.set_instrument_ready(connected is not None)
        self._update_calibrate_action()
        if connected is None:
            self.instrument_status.setText("no instrument")
            self.editor.set_limits(None, None, None)
            self.editor.set_frame_format(None, 2)
            return
        inst = connected.instrument
        self.instrument_status.setText(f"{connected.choice.describe()}: connected")
        self.editor.set_limits(inst.galvo.limits, inst.camera.limits, inst.laser.limits)
        self.editor.set_frame_format(connected.shape, 1 if connected.bit_depth <= 8 else 2)
        if self.calibration_file is None and connected.builtin_calibration is not None:
            self._set_calibration(
                connected.builtin_calibration, f"built-in calibration of {connected.choice.describe()}"
            )

    def use_calibration(self, path: Path | None, *, quiet: bool = False) -> None:
        """Make the file at ``path`` (None: the instrument's built-in one) the active calibration."""
        if path is None:
            connected = self.instrument_panel.connected
            if connected is None or connected.builtin_calibration is None:
                self._error(
                    "No built-in calibration",
                    "the connected instrument has none (or none is connected)",
                    "Connect the virtual stage, or load a calibration file.",
                )
                return
            self.calibration_file = None
            self._set_calibration(
                connected.builtin_calibration, f"built-in calibration of {connected.choice.describe()}"
            )
            return

        def loaded(calibration: Calibration) -> None:
            self.calibration_file = path
            self._set_calibration(calibration, str(path))

        def failed(exc: BaseException) -> None:
            if quiet:
                log.warning("the saved calibration file could not be used: %s", exc)
            else:
                self._error("The calibration file was not loaded", exc)

        self.disk_tasks.submit(lambda: load_calibration(path), loaded, failed)

    def _set_calibration(self, calibration: Calibration, source: str) -> None:
        self.calibration, self.calibration_source = calibration, source
        self.scan_panel.set_calibration_text(source)
        log.info("calibration: %s", source)

        def masks() -> np.ndarray:  # about 0.3 s of solid angles: not on the GUI thread
            return overlay_rgba(
                calibration.fisheye_calibration(), calibration.ports(), calibration.sphere.object_radius
            )

        def show(overlay: np.ndarray) -> None:
            if self.calibration is calibration:  # not replaced meanwhile
                self.fisheye.set_calibration(calibration, overlay=overlay)

        self.disk_tasks.submit(masks, show, lambda exc: self._error("The calibration's masks failed", exc))

    # --- scans ------------------------------------------------------------------------------------
    def start_scan(self) -> None:
        """Start the plan in the editor into the output directory, on the connected instrument."""
        if self.controller.active:
            return
        connected = self.instrument_panel.connected
        plan, out = self.editor.plan(), self.scan_panel.output_path()
        refusal = why_not_start(
            connected=connected is not None,
            plan_problems=None if plan is not None else self.editor.problems(),
            has_output=out is not None,
            has_calibration=self.calibration is not None,
            wizard_open=self.calibration_wizard is not None,
            object_out=connected is not None and object_out(connected.instrument.contents),
        )
        if refusal is not None:
            self._error(refusal.title, refusal.reason, refusal.todo or None)
            return
        if connected is None or plan is None or out is None or self.calibration is None:
            return  # refused above; this narrows the types
        try:
            self.controller.start_new(plan, out, connected, self.calibration)
        except ValueError as exc:
            self._error("The scan did not start", exc)
            return
        self.scan_status.setText(f"creating {out}")
        self._update_calibrate_action()

    def resume_dataset(self, path: Path) -> None:
        if self.controller.active or self.calibration_wizard is not None:
            return
        self.scan_status.setText(f"reopening {path}")
        self.controller.resume_dataset(path)
        self._update_calibrate_action()

    def toggle_pause(self) -> None:
        if self.session is None or not self.controller.active:
            return
        if self.session.state is RunState.PAUSED:
            self.controller.resume()
        else:
            self.controller.pause()

    def request_abort(self) -> None:
        """Ask, then stop after the current point (what is written is kept)."""
        if self.session is None or not self.controller.active:
            return
        block = self.session.setup.plan.block
        self._dialogs.append(
            confirm(
                self,
                "Abort the scan?",
                "Abort the scan?",
                "Every finished block stays on disk. The block being acquired "
                f"(up to {block[0] * block[1]} frames) is discarded and taken again when you resume "
                "(File > Resume interrupted scan).",
                yes="Abort scan",
                on_yes=self.controller.abort,
            )
        )
        self._dialogs[-1].setProperty("about", "abort")

    def _not_started(self, what: str, exc: BaseException, todo: str) -> None:
        self.scan_status.setText(f"not started: {what}")
        self._update_calibrate_action()
        self._error(what, exc, todo or None)

    def _scan_started(self, session: ScanSession) -> None:
        self.save_settings()  # the choices that made this scan survive a crash of the application
        self.session = session
        self.finished_event = None
        self.monitors.attach(session)
        self.instrument_panel.set_locked(True)
        self.scan_panel.set_state(RunState.RUNNING)
        self.scan_panel.begin_progress(session.start_counts)
        self.scan_status.setText(f"scanning into {session.setup.dataset.path}")
        if session.setup.calibration is not self.calibration:  # a resumed dataset brings its own
            self._set_calibration(session.setup.calibration, f"recorded in {session.setup.dataset.path}")

    def _scan_state(self, event: RunEvent) -> None:
        self.scan_panel.set_state(event.state, event.message)
        self.scan_panel.show_progress(event)
        self._update_scan_actions(event.state)
        path = self.session.setup.dataset.path if self.session else ""
        status = running_status(event.state, path)
        if status is not None:
            self.scan_status.setText(status)
        if event.state.active and event.reason is not Reason.STARTED:
            detail = "" if event.reason is Reason.PAUSED_BY_USER else event.message  # "paused" says no more
            log.info("scan %s%s", event.state.value, f": {detail}" if detail else "")
        if event.state is RunState.PAUSED and event.reason.fault:
            self._error(FAULT_TITLE, fault_detail(event.message), FAULT_TODO)

    def _scan_finished(self, event: RunEvent) -> None:
        self.finished_event = event
        self._update_scan_actions(event.state)
        self._update_calibrate_when_idle()
        questions = [b for b in self._dialogs if b.objectName() == "confirm-dialog" and b.isVisible()]
        quit_pending = any(b.property("about") == "quit" for b in questions)
        for box in questions:  # a question about the running scan has no object any more
            box.close()
        self.monitors.redraw(final=True)
        self.instrument_panel.set_locked(False)
        self.scan_panel.set_state(event.state, event.message)
        path = self.session.setup.dataset.path if self.session else None
        out = self.scan_panel.output_path()
        if out is not None and path is not None and out == path:  # that name is taken now: propose the next
            self.scan_panel.set_output_path(default_dataset_path(out.parent))
        self.scan_status.setText(finished_status(event.state, path))
        self.finished_dataset = path if event.state is RunState.DONE else None
        self.actions_by_key["process_scan"].setEnabled(self.finished_dataset is not None)
        if event.state is RunState.FAILED:
            self._error(
                "The scan failed",
                event.message,
                f"Finished blocks are kept: File > Resume interrupted scan ({path}).",
            )
        if self._close_after_scan or quit_pending:  # the operator asked to quit: nothing runs now
            self._close_after_scan = False
            self.close()

    def _update_scan_actions(self, state: RunState | None) -> None:
        self.actions_by_key["pause"].setEnabled(state is not None and state.can_pause)
        self.actions_by_key["abort"].setEnabled(state is not None and state.can_abort)
        self.actions_by_key["start"].setEnabled(state is None or state.final)
        self._update_calibrate_action()

    # --- processing -------------------------------------------------------------------------------
    def process_finished_scan(self) -> None:
        """The Process dialog on the dataset of the scan that finished last (complete)."""
        if self.finished_dataset is not None:
            self.open_process_dialog(self.finished_dataset)

    def choose_dataset_to_process(self) -> None:
        chosen = self._ask_dataset("A complete dataset to process")
        if chosen is not None:
            self.open_process_dialog(chosen)

    def _ask_dataset(self, title: str) -> Path | None:
        """A dataset folder the operator picks, starting in the folder the scans go to."""
        folder = self.scan_panel.output_path()
        start = str(folder.parent) if folder is not None else str(Path.home())
        chosen = QFileDialog.getExistingDirectory(self, title, start)
        return Path(chosen) if chosen else None

    def open_process_dialog(self, dataset: Path) -> QtProcessDialog:
        """The Process dialog on ``dataset`` (one per dataset: asked again, the open one comes forward);
        its Relight opens the relight window on the result."""
        key = dataset.resolve()
        dialog = self.process_dialogs.get(key)
        if dialog is None:
            dialog = QtProcessDialog(
                dataset,
                relight=self.open_relight_window,
                on_processed=lambda path: self.scan_status.setText(processed_status(path)),
                parent=self,
            )
            dialog.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)
            self.process_dialogs[key] = dialog
            dialog.destroyed.connect(lambda: self.process_dialogs.pop(key, None))
        dialog.show()
        dialog.raise_()
        return dialog

    def choose_dataset_to_verify(self) -> None:
        chosen = self._ask_dataset("A dataset to verify")
        if chosen is not None:
            self.verifier.verify(chosen)

    # --- relighting -------------------------------------------------------------------------------
    def choose_dataset_to_relight(self) -> None:
        chosen = self._ask_dataset("A processed dataset to relight")
        if chosen is not None:
            self.open_relight_window(chosen)

    def open_relight_window(self, dataset: Path) -> QtPreviewWindow | None:
        """A relighting window on ``dataset`` (it says what is wrong if the dataset has no preview); a
        complete dataset without a field is offered for processing first (None: nothing opened)."""
        if field_state(dataset) != "processed" and DatasetReadiness.read(dataset).problem == "":

            def process() -> None:
                self.open_process_dialog(dataset)

            self._dialogs.append(
                confirm(
                    self,
                    "Process the dataset first?",
                    f"{dataset} has no reflectance field yet: it must be processed before it can be relit.",
                    "Processing reads its raw frames once (it can be cancelled and continued); Relight "
                    "opens when it is done.",
                    yes="Process",
                    on_yes=process,
                )
            )
            return None
        window = QtPreviewWindow(dataset)
        window.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)
        self.relight_windows.append(window)
        window.destroyed.connect(lambda: self.relight_windows.remove(window))
        window.show()
        return window

    # --- calibration wizard -----------------------------------------------------------------------
    def _update_calibrate_when_idle(self, tries: int = 100) -> None:
        """The final event is queued from the scan thread before the thread has ended (it still closes
        the dataset), so the controller may be active a moment longer: look again every 50 ms, up to
        5 s, so that Calibrate comes back once it is free."""
        self._update_calibrate_action()
        if self.controller.active and tries > 0:
            QTimer.singleShot(50, self, lambda: self._update_calibrate_when_idle(tries - 1))

    def _update_calibrate_action(self) -> None:
        """Calibrate needs a connected instrument that no scan and no other wizard is using; so does
        moving the object (on an instrument that can: ``Instrument.contents``)."""
        connected = self.instrument_panel.connected
        free = connected is not None and not self.controller.active and self.calibration_wizard is None
        self.actions_by_key["calibrate"].setEnabled(free)
        contents = connected.instrument.contents if connected is not None else None
        move = self.actions_by_key["sphere_object"]
        move.setEnabled(free and contents is not None and contents.has_object)
        text = "Put the object &back" if object_out(contents) else "&Take the object out"
        move.setText(f"{text} (for a calibration)" if text.endswith("out") else text)

    def move_sphere_object(self) -> None:
        """Take the object out of the sphere, or put it back (an instrument that can: the virtual stage)."""
        if self.actions_by_key["sphere_object"].isEnabled():
            self.instrument_panel.move_object()

    def open_calibration_wizard(self) -> None:
        """Calibrate the connected instrument step by step, starting from the active calibration.

        The wizard is window-modal (no scan can start meanwhile) and turns the live view off: its steps
        own the camera. Only its last page changes the active calibration (``use_calibration``).
        """
        connected = self.instrument_panel.connected
        if connected is None or self.controller.active or self.calibration_wizard is not None:
            return
        nominal, source = self.calibration, self.calibration_source
        if nominal is None and connected.builtin_calibration is not None:
            nominal, source = (
                connected.builtin_calibration,
                f"built-in calibration of {connected.choice.describe()}",
            )
        if nominal is None:
            self._error(
                "The calibration wizard did not open",
                "there is no calibration to start from",
                "Load the rig's design calibration (File > Load calibration): it gives the ports, the "
                "sensor's constants and the laser frame's first guess.",
            )
            return
        self.instrument_panel.stop_live_view()
        out = self.scan_panel.output_path()
        wizard = QtCalibrationWizard(
            connected.instrument,
            nominal,
            device_tasks=self.device_tasks,
            disk_tasks=self.disk_tasks,
            instrument_name=connected.choice.describe(),
            nominal_source=source,
            saturation_dn=connected.saturation_dn,
            folder=out.parent if out is not None else Path.home() / "dualstage-scans",
            use_calibration=self.use_calibration,
            parent=self,
        )
        wizard.finished.connect(lambda _result: self._calibration_wizard_closed(wizard))
        self.calibration_wizard = wizard
        self._update_calibrate_action()
        wizard.open()

    def _calibration_wizard_closed(self, wizard: QtCalibrationWizard) -> None:
        self.calibration_wizard = None
        self._update_calibrate_action()
        if self.instrument_panel.connected is not None:
            self.instrument_panel.refresh_status()  # queued after the wizard's restore of the settings
        wizard.deleteLater()

    # --- monitors ---------------------------------------------------------------------------------
    def _display_tick(self) -> None:
        """One monitor per tick (``models/display_schedule.py``)."""
        tick = self.schedule.next()
        if tick.kind == "frame":
            self._frame_tick()
        else:
            self.monitors.redraw(curves=tick.kind == "curves", plot=tick.plot)

    def _frame_tick(self) -> None:
        frame = None
        event = self.session.latest.take() if self.session is not None else None
        if event is not None:  # the scan's newest frame (also its very last, once it has ended)
            frame = event.frame
            self.scan_panel.show_progress(event)
        elif not self.controller.active:
            frame = self.instrument_panel.take_live_frame()
            if frame is not None:  # the bounce-light monitor follows the live view too
                self.monitors.show_live(frame, self.calibration)
        if frame is None:
            return
        connected = self.instrument_panel.connected
        black = self.calibration.camera.black_level_dn if self.calibration else 0.0
        saturation = connected.saturation_dn if connected else float(np.iinfo(frame.image.dtype).max)
        self.fisheye.show_frame(
            frame.image, exposure_s=frame.meta.exposure, black_dn=black, saturation_dn=saturation
        )

    def _check_disk(self) -> None:
        out = self.scan_panel.output_path()
        if out is None:
            return
        self.disk_tasks.submit(
            lambda: free_bytes(out),
            lambda free: self.disk_status.setText(f"disk free: {free / 1e9:.1f} GB at {out.parent}"),
            lambda exc: self.disk_status.setText("disk: ?"),
        )

    # --- help, errors, closing --------------------------------------------------------------------
    def show_shortcuts(self) -> None:
        rows = "".join(
            f"<tr><td><b>{sc}</b></td><td>{text.replace('&', '')}</td></tr>"
            for text, sc, _ in SHORTCUTS.values()
            if sc
        )
        box = QMessageBox(
            QMessageBox.Icon.Information,
            "Keyboard shortcuts",
            f"<table>{rows}</table>",
            QMessageBox.StandardButton.Ok,
            self,
        )
        box.open()
        self._dialogs.append(box)

    def _error(self, what: str, exc: BaseException | str, todo: str | None = None) -> None:
        self._dialogs = [d for d in self._dialogs if d.isVisible()]
        self._dialogs.append(show_error(self, what, exc, todo))

    def closeEvent(self, event: QCloseEvent) -> None:
        if self.controller.active:
            event.ignore()

            def stop_and_quit() -> None:
                self._close_after_scan = True
                self.controller.abort()

            self._dialogs.append(
                confirm(
                    self,
                    "A scan is running",
                    "A scan is running. Stop it and quit?",
                    "Every finished block stays on disk; resume later with File > Resume interrupted scan.",
                    yes="Stop and quit",
                    on_yes=stop_and_quit,
                )
            )
            self._dialogs[-1].setProperty("about", "quit")
            return
        self.save_settings()
        for timer in (self.display_timer, self.disk_timer):
            timer.stop()
        self.device_tasks.submit(self.devices.disconnect)
        self.device_tasks.shutdown(wait=True)  # the laser is switched off before the window goes
        self.disk_tasks.shutdown(wait=True)
        self.log_panel.detach()
        super().closeEvent(event)
