"""Bounce-light plots: the sphere's mean radiance and the bounce light subtracted for it, frame by frame."""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence

import numpy as np
import pyqtgraph as pg
from numpy.typing import NDArray
from PySide6.QtCore import Qt
from PySide6.QtGui import QFont
from PySide6.QtWidgets import QGridLayout, QLabel, QVBoxLayout, QWidget

from dualstage.instrument.units import format_seconds

from .steady_label import make_steady, steady_label

pg.setConfigOptions(imageAxisOrder="row-major")

CHANNEL_PENS = ((230, 60, 60), (60, 200, 60), (70, 120, 255))
#: Large enough to read from a step away from the screen.
VALUE_POINT_SIZE = 16
AXIS_WIDTH = 72  # pixels: room for the axis's label and five-digit tick labels
#: Each plot's least size, pixels: a curve, its ticks and its title stay readable in a small dock.
PLOT_MIN_HEIGHT = 95
PLOT_MIN_WIDTH = 320
NO_VALUE = "—"
RHO = "\N{GREEK SMALL LETTER RHO}"  # spelt out: ruff flags a literal rho as a look-alike of p


_PREFIXES = ((1e9, "G"), (1e6, "M"), (1e3, "k"))


def si_value(value: float) -> str:
    """``value`` with 3 significant digits and an SI prefix from a thousand up (``396``, ``1.20 k``,
    ``15.0 M``): short enough to read from a step away, in a column as narrow as ``888 k``."""
    if not math.isfinite(value):
        return NO_VALUE
    for scale, prefix in _PREFIXES:
        if abs(value) >= scale * 0.9995:
            return f"{three_significant(value / scale)} {prefix}"
    return three_significant(value)


def percent_text(value: float) -> str:
    """A percentage in at most five characters: ``0``, ``<0.01``, ``0.023``, ``12.3``, ``100``."""
    if not math.isfinite(value):
        return NO_VALUE
    if value == 0:
        return "0"
    if value < 0.01:
        return "<0.01"
    return f"{value:.2g}" if value < 1 else three_significant(value)


def exposure_text(seconds: float) -> str:
    """``2 µs``, ``500 µs``, ``4 ms``, ``1.5 s`` (``units.format_seconds``)."""
    return format_seconds(seconds)


def three_significant(value: float) -> str:
    """``value`` with 3 significant digits, positional below a million (``1230``, ``4.50``, ``0.0123``)."""
    if not math.isfinite(value):
        return NO_VALUE
    if value != 0 and not 1e-3 <= abs(value) < 1e6:
        return f"{value:.2e}"
    text = np.format_float_positional(value, precision=3, unique=False, fractional=False, trim="k")
    return text.rstrip(".")


class QtBounceMonitor(QWidget):
    """Per-frame plots of L_avg (DN/s, 3 channels), rho L_avg, saturated %, frames/s and dropped frames.

    ``update_series`` takes the whole series so far; curves downsample to the view (peak method) and
    clip to the visible range, so a redraw costs about the same at 1e5 frames as at 1e3.
    """

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.graphics = pg.GraphicsLayoutWidget()
        titles = (  # (key, title, the vertical axis's units)
            ("bounce", f"L_avg (solid), {RHO}·L_avg (dashed)", "DN/s"),
            ("saturated", "saturated pixels", "%"),
            ("fps", "frame rate", "frames/s"),
            ("dropped", "dropped frames (cumulative)", "frames"),
        )
        self.plots: dict[str, pg.PlotItem] = {}
        for row, (key, title, units) in enumerate(titles):
            plot = self.graphics.addPlot(row=row, col=0, title=title)
            left = plot.getAxis("left")
            # the units alone: a name beside them is longer than these plots are high (it is the title)
            if key == "bounce":
                left.setLabel(units=units)  # "kDN/s": ticks of 100, 200 read better than 100000, 200000
            else:
                left.setLabel(units)  # no SI prefix: "m%" and "kframes" read badly
                left.enableAutoSIPrefix(False)
            left.setWidth(AXIS_WIDTH)  # new tick labels must not re-lay out the plots
            plot.setMinimumHeight(PLOT_MIN_HEIGHT)
            plot.showGrid(x=True, y=True, alpha=0.25)
            plot.setDownsampling(auto=True, mode="peak")
            plot.setClipToView(True)
            if row:
                plot.setXLink(self.plots["bounce"])
            plot.enableAutoRange(axis="x", enable=False)  # the frame axis is set in steps (_frame_range)
            self.plots[key] = plot
        self.graphics.setMinimumSize(PLOT_MIN_WIDTH, len(titles) * PLOT_MIN_HEIGHT + 40)
        self.plots["dropped"].setLabel("bottom", "frame (this session)")
        for key in ("bounce", "saturated", "fps"):  # x is linked: one frame axis, at the bottom, is enough
            self.plots[key].hideAxis("bottom")
        bounce = self.plots["bounce"]
        self.l_avg_curves = [bounce.plot(pen=pg.mkPen(c, width=1)) for c in CHANNEL_PENS]
        self.bounce_curves = [
            bounce.plot(pen=pg.mkPen(c, width=1, style=Qt.PenStyle.DashLine)) for c in CHANNEL_PENS
        ]
        self.saturated_curve = self.plots["saturated"].plot(pen=pg.mkPen((255, 80, 80)))
        self.fps_curve = self.plots["fps"].plot(pen=pg.mkPen((220, 220, 220)))
        self.dropped_curve = self.plots["dropped"].plot(pen=pg.mkPen((255, 200, 0)))

        font = QFont()
        font.setPointSize(VALUE_POINT_SIZE)
        font.setBold(True)
        self.l_avg_label = QLabel()
        self.bounce_label = QLabel()
        self.saturated_label = QLabel()
        self.fps_label = QLabel()
        self.dropped_label = QLabel()
        values = QGridLayout()
        values.setHorizontalSpacing(VALUE_POINT_SIZE // 2)
        names = (
            "L_avg\nDN/s",
            f"{RHO}·L_avg\nDN/s",
            "saturated\n%",
            "frame rate\nframes/s",
            "dropped\nframes",
        )
        for col, (name, label) in enumerate(zip(names, self._value_labels(), strict=True)):
            label.setFont(font)
            label.setAlignment(Qt.AlignmentFlag.AlignCenter)
            make_steady(label)  # a new value must not re-lay out the plots below
            label.setMinimumWidth(label.fontMetrics().horizontalAdvance("888 k"))
            heading = steady_label(name)
            heading.setMinimumHeight(2 * heading.fontMetrics().lineSpacing() + 2)  # two lines: name, unit
            heading.setAlignment(Qt.AlignmentFlag.AlignCenter)
            heading.setToolTip(name.replace("\n", ", "))
            values.addWidget(heading, 0, col)
            values.addWidget(label, 1, col)
        # Which exposure the numbers are of: where the laser lights the wall directly its spot clips in all
        # but the shortest exposure, so the quick L_avg of that pass is higher there than of the others.
        self.exposure_label = steady_label("")
        self._pass_lines: list[pg.InfiniteLine] = []
        self._frame_end = (0.0, 0.0)  # the frame axis's start and span (_frame_range); clear() resets it
        layout = QVBoxLayout(self)
        layout.addLayout(values)
        layout.addWidget(self.exposure_label)
        layout.addWidget(self.graphics, 1)
        for key in ("saturated", "fps", "dropped"):  # counts and rates: never below zero
            self.plots[key].setLimits(yMin=0)
        self.clear()

    def update_series(
        self,
        *,
        frame: NDArray[np.number],
        l_avg: NDArray[np.floating],
        saturated: NDArray[np.floating],
        fps: NDArray[np.floating],
        dropped: NDArray[np.number],
        rho: float | Sequence[float],
        curves: bool = True,
        exposure: NDArray[np.floating] | None = None,
        plots: Collection[str] | None = None,
        exposure_index: NDArray[np.integer] | None = None,
        passes: int | None = None,
    ) -> None:
        """Replace the plotted series; all of length N (frame numbers, ``l_avg`` shape ``(N, 3)`` in DN/s,
        ``saturated`` a fraction of pixels in [0, 1], ``fps`` in frames/s, ``dropped`` cumulative counts).

        ``rho`` is the sphere's albedo, one number or one per channel (``Calibration.sphere.albedo``):
        ``rho * l_avg`` is the uniform bounce light subtracted from each frame.
        The big labels show the last values (L_avg as the mean of the channels). With ``curves`` False
        only the labels change: the plots are the costly part (about 10 ms a redraw), so a caller may
        redraw them less often than the numbers. ``exposure`` (N,) seconds, when given, names the newest
        frame's exposure. ``exposure_index`` (N,) is each frame's place in the bracket (0-based) and
        ``passes`` the number of passes of a ``bracket = "pass"`` scan (None for ``"point"``): with both
        the label names the newest frame's pass ("pass 2 of 3", whichever pass the session began in: a
        resumed scan starts part-way) and a dotted line marks where each pass begins.
        ``plots`` (keys of ``self.plots``) redraws only those: a caller can spread the plots over several
        event-loop turns. The frame axis grows in steps of 1, 2, 5 x 10^k, so that redrawing one plot
        does not move (and repaint) the others it is linked to.
        """
        x = np.asarray(frame, dtype=np.float64)
        n = x.shape[0]
        l_avg = np.asarray(l_avg, dtype=np.float64).reshape(n, 3)
        saturated_pc = 100.0 * np.asarray(saturated, dtype=np.float64)
        fps_a = np.asarray(fps, dtype=np.float64)
        dropped_a = np.asarray(dropped, dtype=np.float64)
        for name, series in (("saturated", saturated_pc), ("fps", fps_a), ("dropped", dropped_a)):
            if series.shape != (n,):
                raise ValueError(f"{name} has shape {series.shape}, frame has ({n},)")
        albedo = np.broadcast_to(np.asarray(rho, dtype=np.float64), (3,))
        if n == 0:
            self.clear()
            return
        bounce = l_avg * albedo
        if curves:
            chosen = set(self.plots) if plots is None else set(plots)
            self._frame_range(x)
            if "bounce" in chosen:
                for c in range(3):
                    self.l_avg_curves[c].setData(x, l_avg[:, c])
                    self.bounce_curves[c].setData(x, bounce[:, c])
            for key, curve, series in (
                ("saturated", self.saturated_curve, saturated_pc),
                ("fps", self.fps_curve, fps_a),
                ("dropped", self.dropped_curve, dropped_a),
            ):
                if key in chosen:
                    curve.setData(x, series)
        self.l_avg_label.setText(si_value(float(l_avg[-1].mean())))
        self.bounce_label.setText(si_value(float(bounce[-1].mean())))
        self.saturated_label.setText(percent_text(float(saturated_pc[-1])))
        if exposure is not None:
            index = None if exposure_index is None or passes is None else np.asarray(exposure_index)
            self._show_exposure(x, np.asarray(exposure, dtype=np.float64), index, passes, curves=curves)
        self.fps_label.setText(three_significant(float(fps_a[-1])))
        last_dropped = float(dropped_a[-1])
        self.dropped_label.setText(f"{int(last_dropped)}" if math.isfinite(last_dropped) else NO_VALUE)

    def _show_exposure(
        self,
        x: NDArray[np.float64],
        exposure: NDArray[np.float64],
        index: NDArray[np.integer] | None,
        passes: int | None,
        *,
        curves: bool,
    ) -> None:
        text = f"newest frame: exposure {exposure_text(float(exposure[-1]))}"
        if index is not None and passes is not None:
            text += f", pass {int(index[-1]) + 1} of {passes}"
        self.exposure_label.setText(text)
        if not curves:
            return
        starts = np.flatnonzero(np.diff(index) != 0) + 1 if index is not None else np.zeros(0, dtype=np.int64)
        while len(self._pass_lines) < len(starts):
            line = pg.InfiniteLine(angle=90, pen=pg.mkPen((160, 160, 160), style=Qt.PenStyle.DotLine))
            self.plots["bounce"].addItem(line)
            self._pass_lines.append(line)
        for line in self._pass_lines[len(starts) :]:
            self.plots["bounce"].removeItem(line)
        del self._pass_lines[len(starts) :]
        for line, start in zip(self._pass_lines, starts, strict=True):
            line.setValue(float(x[start]))

    def _frame_range(self, x: NDArray[np.float64]) -> None:
        """From the first frame kept (0 in a scan; the live view keeps the newest) over 1, 2, 5 x 10^k."""
        start = float(x[0]) if x.size else 0.0
        span = float(x[-1]) + 1.0 - start if x.size else 1.0
        step = 10.0 ** math.floor(math.log10(span))
        nice = next(m * step for m in (1.0, 2.0, 5.0, 10.0) if m * step >= span)
        if (start, nice) != self._frame_end:
            self._frame_end = (start, nice)
            self.plots["bounce"].setXRange(start, start + nice, padding=0.0)  # linked: every plot follows

    def clear(self) -> None:
        """Empty every plot and show no values (a new scan)."""
        for curve in (
            *self.l_avg_curves,
            *self.bounce_curves,
            self.saturated_curve,
            self.fps_curve,
            self.dropped_curve,
        ):
            curve.setData([], [])
        for label in self._value_labels():
            label.setText(NO_VALUE)
        self.exposure_label.setText("")
        self._frame_end = (0.0, 0.0)
        for line in self._pass_lines:
            self.plots["bounce"].removeItem(line)
        self._pass_lines = []

    def _value_labels(self) -> tuple[QLabel, ...]:
        return self.l_avg_label, self.bounce_label, self.saturated_label, self.fps_label, self.dropped_label
