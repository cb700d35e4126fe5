"""The scan progress image: the virtual camera's picture filling in, one scan pixel per laser position."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pyqtgraph as pg
from numpy.typing import NDArray
from PySide6.QtCore import QPointF, Signal
from PySide6.QtWidgets import QComboBox, QHBoxLayout, QLabel, QVBoxLayout, QWidget

from .steady_label import steady_label

pg.setConfigOptions(imageAxisOrder="row-major")

#: Not yet scanned. Finite values use the full black-to-white ramp, so this grey says "no data" only by
#: context (the unscanned rows after the scan line); it is neutral so it never reads as a colour of data.
UNSCANNED_RGB = (48, 48, 48)
#: Written in an earlier session of a resumed scan, its value not in memory (the picked direction's): done,
#: in a muted blue no grey of data has.
EARLIER_RGB = (40, 80, 130)
EARLIER_TEXT = "done in an earlier session (on disk, not read back)"
#: Robust levels: a few hot pixels (specular glints) must not turn the rest of the image black.
LEVEL_PERCENTILES = (1.0, 99.0)
MODES = {"total reflected energy": "energy", "picked direction": "direction"}


def grey_levels(values: NDArray[np.float64], *, log: bool) -> NDArray[np.uint8] | None:
    """Grey value 0..255 per finite entry of ``values`` (in the order of ``values[np.isfinite(values)]``).

    Linear, or ``log10`` on the log scale (non-positive values are black there), between the
    ``LEVEL_PERCENTILES`` of the finite values; monotonic in the value. None when nothing is finite.
    """
    finite = values[np.isfinite(values)]
    if log:
        positive = finite[finite > 0]
        if positive.size == 0:
            return np.zeros(finite.shape, dtype=np.uint8) if finite.size else None
        floor = positive.min()
        finite = np.log10(np.maximum(finite, floor))
    if finite.size == 0:
        return None
    low, high = np.percentile(finite, LEVEL_PERCENTILES)
    if not high > low:
        high = low + 1.0
    scaled: NDArray[np.float64] = np.clip((finite - low) / (high - low), 0.0, 1.0)
    return np.round(scaled * 255.0).astype(np.uint8)


class QtProgressImage(QWidget):
    """Shows ``update_image`` arrays, shape ``(rows, cols)``, NaN where the scan has not yet been (or
    where its value is on disk only: ``earlier``)."""

    #: ``"energy"`` (total reflected energy per scan pixel) or ``"direction"`` (the picked fisheye pixel).
    mode_changed = Signal(str)

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.graphics = pg.GraphicsLayoutWidget()
        self.view = self.graphics.addViewBox(lockAspect=True, invertY=True, enableMenu=False)
        self.image_item = pg.ImageItem()
        self.view.addItem(self.image_item)
        self.mode_combo = QComboBox()
        for text, key in MODES.items():
            self.mode_combo.addItem(text, key)
        self.scale_combo = QComboBox()
        self.scale_combo.addItems(["log", "linear"])
        self.title_label = steady_label("")
        self.readout_label = steady_label("")
        controls = QHBoxLayout()
        controls.addWidget(QLabel("show"))
        controls.addWidget(self.mode_combo)
        controls.addWidget(self.scale_combo)
        controls.addStretch(1)
        layout = QVBoxLayout(self)
        layout.addLayout(controls)
        layout.addWidget(self.title_label)
        layout.addWidget(self.graphics, 1)
        layout.addWidget(self.readout_label)
        self._values: NDArray[np.float64] | None = None
        self._earlier: NDArray[np.bool_] | None = None
        self.mode_combo.currentIndexChanged.connect(lambda _: self.mode_changed.emit(self.mode()))
        self.scale_combo.currentIndexChanged.connect(self._redraw)
        self.graphics.scene().sigMouseMoved.connect(self._on_mouse_moved)

    def mode(self) -> str:
        """What is shown: ``"energy"`` or ``"direction"``."""
        return str(self.mode_combo.currentData())

    def display_options(self) -> dict[str, bool | str]:
        """The display choices, by their ``MonitorSettings`` names (persisted by the window)."""
        scale, mode = self.scale_combo.currentText(), self.mode_combo.currentText()
        return {"progress_scale": scale, "progress_mode": mode}

    def set_display_options(self, options: Mapping[str, bool | str | None]) -> None:
        """Apply the choices ``display_options`` names; None, or an unknown item, keeps the present one."""
        for key, combo in (("progress_scale", self.scale_combo), ("progress_mode", self.mode_combo)):
            text = options.get(key)
            index = combo.findText(text) if isinstance(text, str) else -1
            if index >= 0:
                combo.setCurrentIndex(index)

    def update_image(
        self, values: NDArray[np.floating], *, title: str, earlier: NDArray[np.bool_] | None = None
    ) -> None:
        """Show ``values`` (shape ``(rows, cols)``, any units, NaN = not yet scanned) under ``title``.

        ``earlier`` (rows, cols) marks scan pixels written in an earlier session of a resumed scan: where
        their value is NaN (not in memory) they are painted ``EARLIER_RGB``, done, not unscanned grey.
        The arrays are copied: the scan may keep filling its own.
        """
        array = np.array(values, dtype=np.float64)
        if array.ndim != 2:
            raise ValueError(f"a progress image has shape (rows, cols), got {array.shape}")
        if earlier is not None and np.shape(earlier) != array.shape:
            raise ValueError(f"earlier has shape {np.shape(earlier)}, the values {array.shape}")
        new_shape = self._values is None or self._values.shape != array.shape
        self._values = array
        self._earlier = None if earlier is None else np.array(earlier, dtype=bool)
        self.title_label.setText(title)
        self._redraw()
        if new_shape:
            self.view.setRange(xRange=(0, array.shape[1]), yRange=(0, array.shape[0]), padding=0.02)

    def _redraw(self) -> None:
        if self._values is None:
            return
        finite = np.isfinite(self._values)
        rgb = np.empty((*self._values.shape, 3), dtype=np.uint8)
        rgb[...] = UNSCANNED_RGB
        if self._earlier is not None:
            rgb[self._earlier & ~finite] = EARLIER_RGB
        grey = grey_levels(self._values, log=self.scale_combo.currentText() == "log")
        if grey is not None:
            rgb[finite] = grey[:, None]
        self.image_item.setImage(rgb, autoLevels=False)

    def _on_mouse_moved(self, scene_pos: QPointF) -> None:
        values = self._values
        if values is None or not self.view.sceneBoundingRect().contains(scene_pos):
            self.readout_label.setText("")
            return
        point = self.image_item.mapFromScene(scene_pos)
        row, col = int(np.floor(point.y())), int(np.floor(point.x()))
        if not (0 <= row < values.shape[0] and 0 <= col < values.shape[1]):
            self.readout_label.setText("")
            return
        value = values[row, col]
        earlier = self._earlier is not None and bool(self._earlier[row, col])
        shown = f"{value:.4g}" if np.isfinite(value) else EARLIER_TEXT if earlier else "not yet scanned"
        self.readout_label.setText(f"row {row}, col {col}: {shown}")
