"""The relighting window: a processed dataset relit in real time while the environment turns.

The view (``qt_preview_gl``) fills the window; the panel beside it holds the environment (the built-in maps,
a file in any supported layout, or a file dropped on the window), the pose as yaw, pitch and roll in
degrees (kept in step with drags and keys), exposure in EV (set automatically from the preview data when the
dataset opens and when the map changes: ``models/preview_exposure.py``), the tone curve, the background
switch, the frame rate of the GPU preview and whether the exact relight is shown, and the exports: a still
(exact, EXR or PNG) and a turntable (exact frames batched over the field, MP4 or an EXR/PNG sequence) with
a progress bar. Disk and exact relights run in a worker (``QtTaskQueue``); the window never waits on them.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from PySide6.QtCore import Qt, QTimer
from PySide6.QtGui import QDragEnterEvent, QDropEvent
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QDockWidget,
    QDoubleSpinBox,
    QFileDialog,
    QFormLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QMainWindow,
    QProgressBar,
    QPushButton,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from dualstage.instrument.dataset import Dataset
from dualstage.instrument.environment import EnvironmentMap
from dualstage.instrument.image_files import write_image
from dualstage.instrument.relight_dataset import relight_dataset
from dualstage.instrument.spot_choices import BACKGROUNDS
from dualstage.instrument.spot_lighting import dataset_alpha, spots_state
from dualstage.instrument.units import format_seconds
from dualstage.processing.envmap.io import READ_SUFFIXES
from dualstage.processing.tonemap import auto_exposure_ev

from ..models.arcball import ViewFrame
from ..models.preview_data import PreviewData, load_preview_data
from ..models.preview_exposure import preview_exposure_ev
from ..models.preview_view import TONEMAPS, PreviewView
from ..preview.gl_preview import GlPreviewRenderer
from ..turntable import write_turntable
from .messages import confirm, show_error
from .preview_gl import QtPreviewGl, frames_per_second
from .steady_label import steady_label
from .tasks import QtTaskQueue

log = logging.getLogger(__name__)

BUILTINS = (
    ("Sun and sky", "builtin:sun-sky"),
    ("Studio", "builtin:studio"),
    ("Directional light, 2 degrees", "builtin:directional?angle=2"),
    ("White", "builtin:white"),
    ("Orientation test map", "builtin:orientation"),
)
ENVIRONMENT_SIZE = 512  # lat-long height of a built-in map: 0.35 degrees a pixel, finer than any texel


#: Save still's background choices: label and ``relight_dataset``'s ``background`` (docs/radiometry.md).
STILL_BACKGROUNDS = (
    ("Sharp (full resolution)", "sharp"),
    ("Blurred (as the fisheye saw it)", "blurred"),
    ("None (object over black, alpha)", "none"),
)


class QtPreviewWindow(QMainWindow):
    """See the module docstring. Opens ``dataset`` (processed, with its preview cache)."""

    def __init__(self, dataset: Path, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("preview-window")
        self.setWindowTitle(f"Relight {dataset.name}")
        self.setAcceptDrops(True)
        self.dataset = dataset
        self.tasks = QtTaskQueue("preview-exact", self)  # exact relights: one at a time, in order
        self.disk = QtTaskQueue("preview-disk", self)
        self.data: PreviewData | None = None
        self.gl: QtPreviewGl | None = None
        self.environment_spec = BUILTINS[0][1]
        self.environment: EnvironmentMap | None = None
        self.exact_busy = False
        self.dialogs: list[Any] = []
        self.exporting: Path | None = None  # the file an export is writing
        self._close_anyway = False  # the operator said to close while it does
        self._build_panel()
        self.status = QLabel(f"loading {dataset} ...")
        self.status.setObjectName("preview-status")
        self.setCentralWidget(self.status)
        background = self.background_box.isChecked()
        self.disk.submit(lambda: self._load(dataset, background), self._loaded, self._load_failed)
        self._fps_timer = QTimer(self, interval=500)
        self._fps_timer.timeout.connect(self._show_rate)
        self.resize(1200, 820)

    # --- loading ------------------------------------------------------------------------------------
    def _load(self, dataset: Path, background: bool) -> tuple[PreviewData, EnvironmentMap, float]:
        """(worker) The preview data, the first map, and the automatic EV of the first pose."""
        data = load_preview_data(dataset)
        env = EnvironmentMap.load(self.environment_spec, size=ENVIRONMENT_SIZE)
        return data, env, preview_exposure_ev(data, env, np.eye(3), background=background)

    def _loaded(self, loaded: tuple[PreviewData, EnvironmentMap, float]) -> None:
        data, env, ev = loaded
        self._set_exposure(ev)
        self.data, self.environment = data, env
        view = PreviewView(ViewFrame.looking_along(data.view_direction))
        self.view = view

        def make_renderer(ctx: Any) -> GlPreviewRenderer:
            return GlPreviewRenderer(ctx, data.transport, data.texels, data.solid_angle, data.fisheye)

        self.gl = QtPreviewGl(
            view,
            make_renderer,
            env,
            data.foreground,
            coverage=data.coverage,
            background_rays=data.background_rays,
        )
        self.gl.exact_requested.connect(self._exact_requested)
        self.gl.pose_changed.connect(self._pose_to_panel)
        self.setCentralWidget(self.gl)
        self.panel.setEnabled(True)
        self._display_from_panel()  # the view starts with the panel's exposure, curve and background
        self._pose_to_panel()
        self._fps_timer.start()
        self.gl.setFocus()
        QTimer.singleShot(0, self._check_gl)

    def _check_gl(self) -> None:
        if self.gl is not None and self.gl.gl_error:
            self.dialogs.append(
                show_error(
                    self,
                    "The preview could not start its OpenGL renderer",
                    self.gl.gl_error,
                    "Exports and dualstage render still work; the preview needs OpenGL 4.3.",
                )
            )

    def _load_failed(self, exc: BaseException) -> None:
        self.status.setText(f"{self.dataset}: {exc}")
        self.dialogs.append(show_error(self, f"{self.dataset} cannot be relit", exc))

    # --- the panel ----------------------------------------------------------------------------------
    def _build_panel(self) -> None:
        panel = QWidget()
        panel.setObjectName("preview-panel")
        layout = QVBoxLayout(panel)
        env_box = QGroupBox("Environment")
        env_layout = QVBoxLayout(env_box)
        self.env_combo = QComboBox()
        for label, spec in BUILTINS:
            self.env_combo.addItem(label, spec)
        self.env_combo.currentIndexChanged.connect(
            lambda _: self.load_environment(self.env_combo.currentData())
        )
        self.env_file_button = QPushButton("Open map file…")
        self.env_file_button.setToolTip(
            "EXR, HDR, PNG or JPEG in any layout (lat-long, angular, mirror ball, cube cross); "
            "or drop a file on the window"
        )
        self.env_file_button.clicked.connect(self._choose_environment_file)
        self.env_label = steady_label("")
        env_layout.addWidget(self.env_combo)
        env_layout.addWidget(self.env_file_button)
        env_layout.addWidget(self.env_label)
        layout.addWidget(env_box)

        pose_box = QGroupBox("Rotation (degrees)")
        pose_layout = QVBoxLayout(pose_box)
        form = QFormLayout()
        pose_layout.addLayout(form)
        self.angle_boxes = []
        for name in ("Yaw", "Pitch", "Roll"):
            box = QDoubleSpinBox()
            box.setRange(-360.0, 360.0)
            box.setDecimals(1)
            box.setSingleStep(5.0)
            box.setKeyboardTracking(False)
            box.valueChanged.connect(self._pose_from_panel)
            form.addRow(name, box)
            self.angle_boxes.append(box)
        hint = QLabel(
            "Drag the image to turn the environment: across about the world's up (yaw), up and down "
            "about the view's right (pitch); Shift-drag turns it freely. Arrow keys and Page Up/Down "
            "turn it 5 degrees (Shift: 1)."
        )
        hint.setWordWrap(True)
        pose_layout.addWidget(hint)
        layout.addWidget(pose_box)

        look_box = QGroupBox("Display")
        look = QFormLayout(look_box)
        self.exposure_box = QDoubleSpinBox()
        self.exposure_box.setRange(-20.0, 20.0)
        self.exposure_box.setSingleStep(0.5)
        self.exposure_box.setSuffix(" EV")
        self.exposure_box.setToolTip(
            "Set automatically when the dataset opens and when the environment map changes (from the "
            "preview); a value set by hand holds until the next map. Auto sets it from the exact relight."
        )
        self.exposure_box.valueChanged.connect(self._display_from_panel)
        self.tonemap_combo = QComboBox()
        for name in TONEMAPS:
            self.tonemap_combo.addItem(
                {"linear": "Linear (clip)", "srgb": "sRGB", "filmic": "Filmic"}[name], name
            )
        self.tonemap_combo.setCurrentIndex(TONEMAPS.index("srgb"))
        self.tonemap_combo.currentIndexChanged.connect(self._display_from_panel)
        self.background_box = QCheckBox("Environment behind the object")
        self.background_box.setChecked(True)
        self.background_box.toggled.connect(self._display_from_panel)
        self.auto_exposure_button = QPushButton("Auto")
        self.auto_exposure_button.setToolTip(
            "Set the exposure from the exact relight: 99 % of the lit pixels shown stay within white"
        )
        self.auto_exposure_button.setEnabled(False)  # until the first exact relight
        self.auto_exposure_button.clicked.connect(self.auto_exposure)
        exposure_row = QHBoxLayout()
        exposure_row.addWidget(self.exposure_box, 1)
        exposure_row.addWidget(self.auto_exposure_button)
        look.addRow("Exposure", exposure_row)
        look.addRow("Tone curve", self.tonemap_combo)
        look.addRow(self.background_box)
        self.still_background_combo = QComboBox()
        for label, value in STILL_BACKGROUNDS:
            self.still_background_combo.addItem(label, value)
        self.still_background_combo.setToolTip(
            "What Save still writes behind the object: the environment at full resolution along each "
            "laser ray (mirror and glass spots sharp too), the fisheye's blurred view of it, or nothing "
            "(the object over black with its matte as alpha, for a compositor). Needs the matte that "
            "dualstage process measures; a dataset processed before it existed is saved blurred."
        )
        look.addRow("Still's background", self.still_background_combo)
        layout.addWidget(look_box)

        state_box = QGroupBox("Rendering")
        state = QVBoxLayout(state_box)
        self.rate_label = steady_label("GPU preview: -")
        self.rate_label.setObjectName("preview-rate")
        self.mode_label = steady_label("")
        state.addWidget(self.rate_label)
        state.addWidget(self.mode_label)
        layout.addWidget(state_box)

        export_box = QGroupBox("Export (exact)")
        export = QVBoxLayout(export_box)
        self.still_button = QPushButton("Save still…")
        self.still_button.setToolTip(
            "the exact relight of the present pose: EXR (linear radiance, unscaled) or PNG (sRGB, at the "
            "exposure shown)"
        )
        self.still_button.clicked.connect(self._save_still_dialog)
        row = QHBoxLayout()
        self.turntable_frames = QSpinBox()
        self.turntable_frames.setRange(2, 3600)
        self.turntable_frames.setValue(72)
        self.turntable_frames.setSuffix(" frames")
        self.turntable_button = QPushButton("Turntable…")
        self.turntable_button.setToolTip(
            "a full turn about +z from the present pose: MP4, or NAME_%04d.exr/.png"
        )
        self.turntable_button.clicked.connect(self._turntable_dialog)
        row.addWidget(self.turntable_frames)
        row.addWidget(self.turntable_button)
        self.export_progress = QProgressBar()
        self.export_progress.setVisible(False)
        export.addWidget(self.still_button)
        export.addLayout(row)
        # its own line: the rendering state below would overwrite a result as soon as the exact relight lands
        self.export_label = steady_label("")
        export.addWidget(self.export_progress)
        export.addWidget(self.export_label)
        layout.addWidget(export_box)
        layout.addStretch(1)
        panel.setEnabled(False)
        self.panel = panel
        dock = QDockWidget("Relight", self)
        dock.setObjectName("preview-dock")
        dock.setFeatures(QDockWidget.DockWidgetFeature.NoDockWidgetFeatures)
        dock.setWidget(panel)
        self.addDockWidget(Qt.DockWidgetArea.RightDockWidgetArea, dock)

    # --- pose and display ---------------------------------------------------------------------------
    def _pose_to_panel(self) -> None:
        if self.gl is None:
            return
        for box, value in zip(self.angle_boxes, self.view.euler_deg(), strict=True):
            box.blockSignals(True)
            box.setValue(value)
            box.blockSignals(False)
        self._show_mode()

    def _pose_from_panel(self) -> None:
        if self.gl is None:
            return
        yaw, pitch, roll = (box.value() for box in self.angle_boxes)
        self.view.set_euler_deg(yaw, pitch, roll, time.monotonic())
        self.gl.turned()

    def _display_from_panel(self) -> None:
        if self.gl is None:
            return
        self.view.exposure_ev = self.exposure_box.value()
        self.view.set_tonemap(self.tonemap_combo.currentData())
        self.view.background = self.background_box.isChecked()
        self.gl.settings_changed()

    def auto_exposure(self) -> None:
        """Set the exposure from the last exact relight as shown (``tonemap.auto_exposure_ev``): the
        backdrop counts only while the environment is shown behind the object."""
        if self.gl is None or self.gl.exact is None:
            return
        image = self.gl.exact[1]
        if not self.view.background:
            image = image * self.gl.foreground[..., None]
        self._set_exposure(auto_exposure_ev(image))

    def _set_exposure(self, ev: float) -> None:
        """Show ``ev`` in the exposure box (within its range); the view follows the box."""
        low, high = self.exposure_box.minimum(), self.exposure_box.maximum()
        self.exposure_box.setValue(float(np.clip(ev, low, high)))

    def _show_rate(self) -> None:
        if self.gl is not None and self.gl.frames:
            ms = self.gl.last_frame_ms
            self.rate_label.setText(
                f"GPU preview: {frames_per_second(ms):.0f} frames/s ({format_seconds(ms / 1e3)})"
            )
        self._show_mode()

    def _show_mode(self) -> None:
        if self.gl is None:
            return
        if self.view.showing_exact:
            self.mode_label.setText("showing: exact relight")
        elif self.exact_busy:
            self.mode_label.setText("showing: preview (exact running)")
        else:
            self.mode_label.setText("showing: preview")

    # --- environments -------------------------------------------------------------------------------
    def load_environment(self, spec: str) -> None:
        """Use the map ``spec`` (a file or ``builtin:NAME``), loaded in the worker, and expose for it
        (the automatic EV of the present pose, from the preview data)."""
        self.env_label.setText(f"loading {spec} ...")
        data, background = self.data, self.background_box.isChecked()
        rotation = self.view.rotation.copy() if self.gl is not None else np.eye(3)

        def work() -> tuple[EnvironmentMap, float | None]:
            env = EnvironmentMap.load(spec, size=ENVIRONMENT_SIZE)
            ev = None if data is None else preview_exposure_ev(data, env, rotation, background=background)
            return env, ev

        def loaded(result: tuple[EnvironmentMap, float | None]) -> None:
            env, ev = result
            self.environment_spec, self.environment = spec, env
            self.env_label.setText(Path(spec).name if not spec.startswith("builtin:") else "")
            if self.gl is not None:
                self.gl.set_environment(env)
                self.auto_exposure_button.setEnabled(False)  # until the new map's exact relight
            if ev is not None:
                self._set_exposure(ev)

        def failed(exc: BaseException) -> None:
            self.env_label.setText("")
            self.dialogs.append(show_error(self, f"The environment map {spec} was not loaded", exc))

        self.disk.submit(work, loaded, failed)

    def _choose_environment_file(self) -> None:
        patterns = " ".join(f"*{s}" for s in READ_SUFFIXES)
        path, _ = QFileDialog.getOpenFileName(self, "Environment map", "", f"Environment maps ({patterns})")
        if path:
            self.load_environment(path)

    def dragEnterEvent(self, event: QDragEnterEvent) -> None:
        if _dropped_map(event.mimeData().urls()) is not None:
            event.acceptProposedAction()

    def dropEvent(self, event: QDropEvent) -> None:
        path = _dropped_map(event.mimeData().urls())
        if path is not None:
            self.load_environment(str(path))
            event.acceptProposedAction()

    # --- the exact relight --------------------------------------------------------------------------
    def _posed_environment(self, rotation: NDArray[np.float64]) -> EnvironmentMap:
        assert self.environment is not None
        return self.environment.rotated(rotation)

    def _exact_requested(self, revision: int, rotation: NDArray[np.float64]) -> None:
        if self.exact_busy or self.environment is None:
            self.view.requested_revision = -1  # ask again when the running one is done
            return
        self.exact_busy = True
        env = self._posed_environment(rotation)

        def done(image: NDArray[np.float64]) -> None:
            self.exact_busy = False
            if self.gl is not None:
                self.gl.show_exact(revision, image)
                self.auto_exposure_button.setEnabled(self.gl.exact is not None)
            self._show_mode()

        def failed(exc: BaseException) -> None:
            self.exact_busy = False
            log.warning("exact relight failed: %s", exc)
            self.mode_label.setText(f"exact relight failed: {exc}")

        # With the matte, the exact image's background and mirror/glass spots are sharp, as render's
        sharp = self.data is not None and self.data.has_matte

        def exact() -> NDArray[np.float64]:
            if sharp:
                return relight_dataset(self.dataset, env, background="sharp", delta="sharp")
            return relight_dataset(self.dataset, env)

        self.tasks.submit(exact, done, failed)
        self._show_mode()

    # --- exports ------------------------------------------------------------------------------------
    def save_still(self, path: Path) -> None:
        """Write the exact relight of the present pose to ``path``: .exr linear radiance (unscaled, as
        ``dualstage render`` writes it), .png at the exposure shown."""
        if self.environment is None:
            return
        env, exposure = self._posed_environment(self.view.rotation), self._export_exposure(path)

        choice = next(b for b in BACKGROUNDS if b == self.still_background_combo.currentData())

        def work() -> str:
            with _logged_export(path):
                dataset = Dataset.open(self.dataset)
                if spots_state(dataset) != "current":  # processed before the matte: as the fisheye saw it
                    return write_image(path, relight_dataset(self.dataset, env, exposure_ev=exposure)) + (
                        " (background blurred: this dataset has no matte; process it again for one)"
                    )
                image = relight_dataset(
                    self.dataset,
                    env,
                    exposure_ev=exposure,
                    background=choice,
                    delta="sharp",
                )
                alpha = dataset_alpha(dataset) if choice == "none" else None
                return write_image(path, image, alpha=alpha)

        self._export_started("still", path)
        self.tasks.submit(work, lambda note: self._export_done(f"{path} written{note}"), self._export_failed)

    def save_turntable(self, path: Path, frames: int) -> None:
        """Write a turntable of ``frames`` exact frames from the present pose to ``path``."""
        if self.environment is None:
            return
        env, start, exposure = self.environment, self.view.rotation.copy(), self._export_exposure(path)
        self.export_progress.setRange(0, frames)
        progress = self._progress_relay()
        # frames carry no matte: "none" is drawn sharp; a dataset without a matte, blurred
        choice = self.still_background_combo.currentData()
        sharp = self.data is not None and self.data.has_matte
        spots = (
            {"background": "blurred" if choice == "blurred" else "sharp", "delta": "sharp"} if sharp else {}
        )

        def work() -> Path:
            with _logged_export(path):
                return write_turntable(
                    self.dataset,
                    env,
                    path,
                    frames=frames,
                    start=start,
                    exposure_ev=exposure,
                    progress=progress,
                    spots=spots,
                )

        self._export_started("turntable", path)
        self.tasks.submit(work, lambda out: self._export_done(f"{out} written"), self._export_failed)

    def _export_exposure(self, path: Path) -> float:
        """The EV an export to ``path`` is written at: 0 for EXR (radiance), the one shown for 8-bit."""
        return 0.0 if path.suffix.lower() == ".exr" else self.view.exposure_ev

    def _progress_relay(self) -> Any:
        """A ``progress(done, total)`` callable for the worker that updates the bar in the GUI thread."""
        latest = {"done": 0}

        def progress(done: int, total: int) -> None:
            latest["done"] = done  # read by the GUI timer below: no Qt call from the worker

        timer = QTimer(self, interval=100)
        timer.timeout.connect(lambda: self.export_progress.setValue(latest["done"]))
        timer.start()
        self._progress_timer = timer
        return progress

    def _export_started(self, what: str, path: Path) -> None:
        self.exporting = path
        self.still_button.setEnabled(False)
        self.turntable_button.setEnabled(False)
        self.export_progress.setVisible(True)
        if what == "still":
            self.export_progress.setRange(0, 0)  # busy
        self.export_label.setText(f"exporting the {what} ...")

    def _export_finished(self) -> None:
        self.exporting = None
        self.still_button.setEnabled(True)
        self.turntable_button.setEnabled(True)
        self.export_progress.setVisible(False)
        timer = getattr(self, "_progress_timer", None)
        if timer is not None:
            timer.stop()

    def _export_done(self, message: str) -> None:
        self._export_finished()
        self.export_label.setText(message)  # the worker logged it

    def _export_failed(self, exc: BaseException) -> None:
        self._export_finished()
        self.dialogs.append(show_error(self, "The export failed", exc))

    def _save_still_dialog(self) -> None:
        default = str(self.dataset.parent / "relit.exr")
        path, _ = QFileDialog.getSaveFileName(self, "Save the exact relight", default, "Images (*.exr *.png)")
        if path:
            self.save_still(Path(path))

    def _turntable_dialog(self) -> None:
        path, _ = QFileDialog.getSaveFileName(
            self,
            "Save a turntable",
            str(self.dataset.parent / "turntable.mp4"),
            "MP4 video (*.mp4);;EXR sequence (*_%04d.exr);;PNG sequence (*_%04d.png)",
        )
        if path:
            self.save_turntable(Path(path), self.turntable_frames.value())

    def closeEvent(self, event: Any) -> None:
        if self.exporting is not None and not self._close_anyway:
            event.ignore()  # asked first: the export cannot be stopped part way, and goes on unseen

            def close_anyway() -> None:
                self._close_anyway = True
                self.close()

            self.dialogs.append(
                confirm(
                    self,
                    "An export is running",
                    f"{self.exporting} is still being written. Close the window anyway?",
                    "The export goes on in the background until it is done; the main window's log says "
                    "when it is written. Until then the file is incomplete.",
                    yes="Close",
                    on_yes=close_anyway,
                )
            )
            return
        self._fps_timer.stop()
        # nothing new starts; a relight or export already running ends in its worker, its result dropped
        self.tasks.shutdown(wait=False)
        self.disk.shutdown(wait=False)
        super().closeEvent(event)


def _dropped_map(urls: list[Any]) -> Path | None:
    for url in urls:
        path = Path(url.toLocalFile())
        if url.isLocalFile() and path.suffix.lower() in READ_SUFFIXES:
            return path
    return None


@contextlib.contextmanager
def _logged_export(path: Path) -> Iterator[None]:
    """Log, from the worker, that ``path`` was written or why not: the window may be closed by then."""
    try:
        yield
    except Exception as exc:
        log.error("the export to %s failed: %s", path, exc)
        raise
    log.info("%s written", path)
