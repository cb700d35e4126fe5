"""The live fisheye monitor: the latest camera frame, its levels, the direction grid, masks, saturation."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, cast

import numpy as np
import pyqtgraph as pg
from numpy.typing import NDArray
from PySide6.QtCore import QPointF, Qt, QTimer, Signal
from PySide6.QtWidgets import QCheckBox, QComboBox, QHBoxLayout, QLabel, QPushButton, QVBoxLayout, QWidget

from dualstage.instrument.calibration import Calibration
from dualstage.instrument.units import format_seconds
from dualstage.processing.fisheye import FisheyeCalibration

from ..models.exposure_levels import ExposureLevels, same_exposure
from ..models.fisheye_overlay import direction_grid, overlay_rgba, pixel_direction_readout, port_markers
from .steady_label import steady_label

pg.setConfigOptions(imageAxisOrder="row-major")

#: Rec. 709 weights: the false-colour map shows luminance of the black-subtracted camera RGB.
LUMINANCE_WEIGHTS = np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)
#: The histogram is a guide for setting levels, not a measurement: 2 Hz on every 3rd pixel is plenty.
HISTOGRAM_INTERVAL_MS = 500
HISTOGRAM_STRIDE = 3
_SATURATED_LUT = np.array([[0, 0, 0, 0], [255, 0, 0, 255]], dtype=np.uint8)  # mask 0/1 -> clear / red
NO_FRAME = "no frame yet: tick live view (Instrument tab, under the devices) or start a scan"
READOUT_HINT = "point: direction and value; click: pick that direction for the progress image"
_INV_LN10 = np.float32(1.0 / math.log(10.0))
#: A camera frame in DN: uint8, uint16 or float.
Frame = NDArray[np.number[Any]]


class QtFisheyeMonitor(QWidget):
    """Shows camera frames as they arrive (``show_frame``), ~20 per second, on the GUI thread.

    The displayed value is ``raw - black`` in DN, clipped at 0, or ``log10(1 + value)`` on the log scale;
    levels are kept per exposure time (``models/exposure_levels.py``): a frame of a new exposure (the next
    pass of an HDR bracket) gets auto levels, one of an exposure shown before the levels it had then (the
    operator's, when they set them on the histogram); "auto levels" levels the current frame afresh.
    A click inside the image circle picks that fisheye pixel as a lighting direction.
    """

    #: (row, col) index of the picked fisheye pixel, as whole-number floats (its centre is at +0.5).
    direction_picked = Signal(float, float)

    def __init__(self, calibration: Calibration | None = None, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.graphics = pg.GraphicsLayoutWidget()
        self.view = self.graphics.addViewBox(row=0, col=0, lockAspect=True, invertY=True, enableMenu=False)
        self.image_item = pg.ImageItem()
        self.overlay_item = pg.ImageItem()
        self.saturation_item = pg.ImageItem(lut=_SATURATED_LUT, levels=(0, 1))
        self.pick_marker = pg.ScatterPlotItem(symbol="+", size=18, pen=pg.mkPen("c", width=2), brush=None)
        self.port_scatter = pg.ScatterPlotItem(symbol="o", size=9, pen=pg.mkPen("w"), brush=(255, 150, 0))
        for z, item in enumerate(
            (self.image_item, self.overlay_item, self.saturation_item, self.port_scatter, self.pick_marker)
        ):
            item.setZValue(3 * z)  # grid curves go at z = 4, between saturation and ports
            self.view.addItem(item)
        self.histogram = pg.HistogramLUTItem(levelMode="mono")
        self.histogram.setImageItem(self.image_item)
        # pyqtgraph would recompute the histogram on every setImage; we do it on a timer instead
        self.image_item.sigImageChanged.disconnect(self.histogram.imageChanged)
        self.graphics.addItem(self.histogram, row=0, col=1)
        self.grid_curves: list[pg.PlotCurveItem] = []
        self.port_labels: list[pg.TextItem] = []

        self.scale_combo = QComboBox()
        self.scale_combo.addItems(["linear", "log"])
        self.scale_combo.setCurrentText("log")  # the sphere's image spans four decades: log shows all of it
        self.false_colour_box = QCheckBox("false colour")
        self.saturation_box = QCheckBox("saturated")
        self.masks_box = QCheckBox("masks")
        self.grid_box = QCheckBox("grid")
        for box in (self.saturation_box, self.masks_box, self.grid_box):
            box.setChecked(True)
        self.auto_levels_button = QPushButton("auto levels")
        self.readout_label = steady_label(NO_FRAME)
        self.exposure_label = QLabel("exposure 00.000 ms")
        self.exposure_label.setMinimumWidth(self.exposure_label.sizeHint().width())  # no re-layout per frame
        self.exposure_label.setText("")
        controls = QHBoxLayout()
        for widget in (
            self.scale_combo,
            self.false_colour_box,
            self.saturation_box,
            self.masks_box,
            self.grid_box,
            self.auto_levels_button,
        ):
            controls.addWidget(widget)
        controls.addStretch(1)
        layout = QVBoxLayout(self)
        layout.addLayout(controls)
        layout.addWidget(self.graphics, 1)
        readout = QHBoxLayout()
        readout.addWidget(self.readout_label, 1)
        readout.addWidget(self.exposure_label)
        layout.addLayout(readout)

        self._calibration: Calibration | None = None
        self._fisheye: FisheyeCalibration | None = None
        self._raw: Frame | None = None
        self._black = 0.0
        self._saturation = math.inf
        self._lut_key: tuple[object, ...] | None = None
        self._lut: NDArray[np.float32] | None = None
        self._want_auto_levels = True
        self._levels = ExposureLevels()
        self._exposure: float | None = None  # the exposure of the frame shown, s
        self._picked: tuple[int, int] | None = None
        self._histogram_timer = QTimer(self)
        self._histogram_timer.setSingleShot(True)
        self._histogram_timer.setInterval(HISTOGRAM_INTERVAL_MS)
        self._histogram_timer.timeout.connect(self._update_histogram)

        self.scale_combo.currentIndexChanged.connect(self._display_changed)
        self.false_colour_box.toggled.connect(self._display_changed)
        self.auto_levels_button.clicked.connect(self.auto_levels)
        self.saturation_box.toggled.connect(self._saturation_toggled)
        self.masks_box.toggled.connect(self._update_visibility)
        self.grid_box.toggled.connect(self._update_visibility)
        self.graphics.scene().sigMouseMoved.connect(self._on_mouse_moved)
        self.graphics.scene().sigMouseClicked.connect(self._on_mouse_clicked)
        self.set_calibration(calibration)

    # --- public API -----------------------------------------------------------------------------------
    def set_calibration(
        self, calibration: Calibration | None, *, overlay: NDArray[np.uint8] | None = None
    ) -> None:
        """Rebuild the direction grid, port markers and masks for ``calibration``; None removes them.

        ``overlay`` is ``overlay_rgba`` of the calibration when the caller computed it off the GUI thread
        (it takes about 0.3 s at 384 x 384); without it the monitor computes it here.
        """
        self._calibration = calibration
        self._fisheye = None if calibration is None else calibration.fisheye_calibration()
        for item in [*self.grid_curves, *self.port_labels]:
            self.view.removeItem(item)
        self.grid_curves, self.port_labels = [], []
        self.port_scatter.setData([])
        self.overlay_item.clear()
        fisheye = self._fisheye
        if calibration is not None and fisheye is not None:
            for line in direction_grid(fisheye):
                horizon = line.kind == "horizon"
                pen = pg.mkPen((255, 230, 0, 220), width=2) if horizon else pg.mkPen((255, 255, 255, 90))
                curve = pg.PlotCurveItem(line.cols, line.rows, pen=pen, connect="finite")
                curve.setZValue(4)
                curve.setCacheMode(curve.CacheMode.DeviceCoordinateCache)  # static: paint once, blit after
                self.view.addItem(curve)
                self.grid_curves.append(curve)
            markers = port_markers(calibration)
            self.port_scatter.setData([m.col for m in markers], [m.row for m in markers])
            for marker in markers:
                label = pg.TextItem(marker.name, color=(255, 190, 90), anchor=(0.5, 1.2))
                label.setPos(marker.col, marker.row)
                label.setZValue(10)
                label.setCacheMode(label.CacheMode.DeviceCoordinateCache)
                self.view.addItem(label)
                self.port_labels.append(label)
            rgba = overlay
            if rgba is None:
                rgba = overlay_rgba(fisheye, calibration.ports(), calibration.sphere.object_radius)
            self.overlay_item.setImage(rgba, autoLevels=False)
            self.view.setRange(xRange=(0, fisheye.width), yRange=(0, fisheye.height), padding=0.02)
        self._update_visibility()

    def display_options(self) -> dict[str, bool | str]:
        """The display choices, by their ``MonitorSettings`` names (persisted by the window)."""
        return {
            "false_colour": self.false_colour_box.isChecked(),
            "saturated": self.saturation_box.isChecked(),
            "masks": self.masks_box.isChecked(),
            "grid": self.grid_box.isChecked(),
            "fisheye_scale": self.scale_combo.currentText(),
        }

    def set_display_options(self, options: Mapping[str, bool | str | None]) -> None:
        """Apply the choices ``display_options`` names; None, or an unknown scale, keeps the present one."""
        boxes = {
            "false_colour": self.false_colour_box,
            "saturated": self.saturation_box,
            "masks": self.masks_box,
            "grid": self.grid_box,
        }
        for key, box in boxes.items():
            if isinstance(options.get(key), bool):
                box.setChecked(bool(options[key]))
        _choose(self.scale_combo, options.get("fisheye_scale"))

    def show_frame(self, image: Frame, *, exposure_s: float, black_dn: float, saturation_dn: float) -> None:
        """Display one camera frame, shape ``(H, W, C)`` or ``(H, W)``, uint8/uint16/float in DN.

        ``black_dn`` is subtracted for display; pixels with any channel ``>= saturation_dn`` (raw DN) are
        painted red when the highlight is on. The monitor keeps a reference to ``image`` for the cursor
        read-out: the caller must not modify it afterwards. Costs a few milliseconds at 384 x 384 x 3.
        """
        if image.ndim not in (2, 3):
            raise ValueError(f"a camera frame has shape (H, W) or (H, W, C), got {image.shape}")
        new_shape = self._raw is None or self._raw.shape[:2] != image.shape[:2]
        if self._raw is None:
            self.readout_label.setText(READOUT_HINT)
        self._raw, self._black, self._saturation = image, float(black_dn), float(saturation_dn)
        self._follow_exposure(float(exposure_s))
        self.exposure_label.setText(f"exposure {format_seconds(exposure_s)}")
        self._render(auto_levels=self._want_auto_levels)
        if new_shape and self._calibration is None:
            self.view.setRange(xRange=(0, image.shape[1]), yRange=(0, image.shape[0]), padding=0.02)

    def auto_levels(self) -> None:
        """Set the levels to the range of the current frame (or of the next one if none is shown yet);
        the levels kept for other exposures are dropped (each gets auto levels on its next frame)."""
        self._levels.forget()
        if self._raw is None:
            self._want_auto_levels = True
        else:
            self._render(auto_levels=True)

    def picked_pixel(self) -> tuple[int, int] | None:
        """(row, col) index of the last fisheye pixel picked by a click, None before any."""
        return self._picked

    def _follow_exposure(self, exposure_s: float) -> None:
        """On a change of exposure keep the levels of the old one and take those of the new one."""
        previous = self._exposure
        self._exposure = exposure_s
        if previous is None or same_exposure(previous, exposure_s):
            return
        if not self._want_auto_levels:
            low, high = self.histogram.getLevels()
            self._levels.keep(previous, (float(low), float(high)))
        kept = self._levels.levels_for(exposure_s)
        if kept is None:
            self._want_auto_levels = True
        else:
            self._want_auto_levels = False
            self.histogram.setLevels(*kept)

    # --- drawing --------------------------------------------------------------------------------------
    def _linear_lut(self, dtype: np.dtype[np.uint8 | np.uint16]) -> NDArray[np.float32]:
        """``max(dn - black, 0)`` for every integer DN: one gather replaces three passes over the frame."""
        key = (dtype, self._black)
        if key != self._lut_key or self._lut is None:
            levels = np.arange(np.iinfo(dtype).max + 1, dtype=np.float32)
            self._lut = np.maximum(levels - np.float32(self._black), np.float32(0))
            self._lut_key = key
        return self._lut

    def display_values(self, image: Frame) -> NDArray[np.float32]:
        """What the image item shows for ``image`` with the current scale and colour settings, float32.

        ``(H, W, 3)`` in RGB mode, ``(H, W)`` for a mono frame or in false colour (luminance).
        """
        if image.dtype in (np.uint8, np.uint16):
            codes = cast("NDArray[np.uint8 | np.uint16]", image)  # the dtype test does not narrow the type
            value = np.take(self._linear_lut(codes.dtype), codes)
        else:
            value = np.maximum(image.astype(np.float32) - np.float32(self._black), np.float32(0))
        if value.ndim == 3 and value.shape[2] == 1:
            value = value[..., 0]
        if self.false_colour_box.isChecked() and value.ndim == 3:
            value = value[..., :3] @ LUMINANCE_WEIGHTS
        elif value.ndim == 3 and value.shape[2] != 3:
            value = np.ascontiguousarray(value[..., :3])
        if self.scale_combo.currentText() == "log":
            np.log1p(value, out=value)
            value *= _INV_LN10
        return value

    def _render(self, *, auto_levels: bool) -> None:
        if self._raw is None:
            return
        value = self.display_values(self._raw)
        if auto_levels:
            sample = value[::HISTOGRAM_STRIDE, ::HISTOGRAM_STRIDE]
            low, high = float(sample.min()), float(sample.max())
            high = high if high > low else low + 1.0
            self.image_item.setImage(value, autoLevels=False, levels=(low, high))
            self.histogram.setLevels(low, high)
            self._want_auto_levels = False
            self._update_histogram()
        else:
            self.image_item.setImage(value, autoLevels=False)
            if not self._histogram_timer.isActive():
                self._histogram_timer.start()
        if self.saturation_box.isChecked():
            self._render_saturation()

    def _render_saturation(self) -> None:
        raw = self._raw
        if raw is None:
            return
        if raw.ndim == 2:
            mask = raw >= self._saturation
        else:  # per-channel compares: 10x faster than (raw >= s).any(axis=2)
            mask = raw[..., 0] >= self._saturation
            for channel in range(1, raw.shape[2]):
                mask |= raw[..., channel] >= self._saturation
        self.saturation_item.setImage(mask.view(np.uint8), autoLevels=False)

    def _update_histogram(self) -> None:
        value = self.image_item.image
        if value is None:
            return
        sample = value[::HISTOGRAM_STRIDE, ::HISTOGRAM_STRIDE].ravel()
        low, high = float(sample.min()), float(sample.max())
        counts, edges = np.histogram(sample, bins=256, range=(low, high if high > low else low + 1.0))
        self.histogram.plot.setData(0.5 * (edges[:-1] + edges[1:]), counts)

    def _display_changed(self) -> None:
        # a new scale or colour mode changes the units of the levels: start again from the data
        self.histogram.gradient.loadPreset("inferno" if self.false_colour_box.isChecked() else "grey")
        self._levels.forget()
        self._want_auto_levels = True
        self._render(auto_levels=True)

    def _saturation_toggled(self, on: bool) -> None:
        if on:
            self._render_saturation()
        self._update_visibility()

    def _update_visibility(self) -> None:
        has_calibration = self._calibration is not None
        for curve in self.grid_curves:
            curve.setVisible(has_calibration and self.grid_box.isChecked())
        for item in (self.overlay_item, self.port_scatter, *self.port_labels):
            item.setVisible(has_calibration and self.masks_box.isChecked())
        self.saturation_item.setVisible(self.saturation_box.isChecked())

    # --- mouse ----------------------------------------------------------------------------------------
    def _image_position(self, scene_pos: QPointF) -> tuple[float, float] | None:
        """Continuous (row, col) under a scene point, None off the image or outside the view."""
        if self._raw is None or not self.view.sceneBoundingRect().contains(scene_pos):
            return None
        point = self.image_item.mapFromScene(scene_pos)
        row, col = point.y(), point.x()
        if not (0 <= row < self._raw.shape[0] and 0 <= col < self._raw.shape[1]):
            return None
        return row, col

    def _on_mouse_moved(self, scene_pos: QPointF) -> None:
        position = self._image_position(scene_pos)
        if position is None or self._raw is None:
            self.readout_label.setText(READOUT_HINT if self._raw is not None else NO_FRAME)
            return
        row, col = position
        pixel = self._raw[int(row), int(col)]
        values = ", ".join(f"{v:.4g}" for v in np.atleast_1d(pixel))
        value = f"value ({values}) DN" if np.ndim(pixel) else f"value {values} DN"
        where = f"[row {int(row)}, col {int(col)}]"
        if self._fisheye is None:
            self.readout_label.setText(f"no calibration, {value} {where}")
            return
        angles = pixel_direction_readout(self._fisheye, row, col)
        if angles is None:
            self.readout_label.setText(f"outside the image circle, {value} {where}")
        else:
            azimuth, elevation = angles
            self.readout_label.setText(f"azimuth {azimuth:.1f}°, elevation {elevation:.1f}°, {value} {where}")

    def _on_mouse_clicked(self, event: object) -> None:
        if event.button() != Qt.MouseButton.LeftButton:  # type: ignore[attr-defined]
            return
        position = self._image_position(event.scenePos())  # type: ignore[attr-defined]
        if position is None:
            return
        row, col = position
        if self._fisheye is not None and pixel_direction_readout(self._fisheye, row, col) is None:
            return  # no lighting direction outside the circle
        self._picked = (int(row), int(col))
        self.pick_marker.setData([int(col) + 0.5], [int(row) + 0.5])
        self.direction_picked.emit(float(int(row)), float(int(col)))


def _choose(combo: QComboBox, text: object) -> None:
    """Select ``text`` in ``combo`` if it is one of its items."""
    index = combo.findText(text) if isinstance(text, str) else -1
    if index >= 0:
        combo.setCurrentIndex(index)
