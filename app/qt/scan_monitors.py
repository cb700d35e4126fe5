"""The scan's record on the progress image and the bounce-light monitor: what changed, redrawn.

``QtScanMonitors`` keeps which version of the scan record (``models/scan_record.py``) each monitor last
showed, so a redraw costs nothing when no frame arrived, and it holds the progress image's mode and the
fisheye direction the operator picked (kept across scans). Outside scans the bounce-light monitor follows
the live view (``show_live``, ``models/live_record.py``) until the next scan starts.
"""

from __future__ import annotations

from collections.abc import Sequence

from dualstage.instrument.calibration import Calibration
from dualstage.instrument.devices import Frame
from dualstage.instrument.plans.raster_scan import QuickLevel
from dualstage.instrument.scan_runner import quick_level

from ..models.live_record import LiveRecord
from ..models.scan_record import ScanSeries
from ..models.scan_session import ScanSession
from .bounce_monitor import QtBounceMonitor
from .progress_image import QtProgressImage
from .tasks import QtTaskQueue


class QtScanMonitors:
    """Draws ``session``'s record on ``bounce`` and ``progress_image`` (the views it is given), and the
    live view's frames on ``bounce``; ``tasks`` (the disk queue) builds the live view's quick level
    (its solid angles: some 40 ms at 384 x 384) off the GUI thread."""

    def __init__(
        self, bounce: QtBounceMonitor, progress_image: QtProgressImage, tasks: QtTaskQueue | None = None
    ) -> None:
        self.bounce, self.progress_image, self.tasks = bounce, progress_image, tasks
        self.session: ScanSession | None = None
        self.picked: tuple[int, int] | None = None
        self.mode = "energy"
        self._shown: dict[str, int] = {}
        self.live: LiveRecord | None = None
        self.showing_live = False
        self._live_calibration: Calibration | None = None
        self._live_albedo: float | Sequence[float] = 0.0

    def attach(self, session: ScanSession) -> None:
        """Show ``session`` from now on (a new scan): the monitors start empty."""
        self.session, self._shown, self.showing_live = session, {}, False
        if self.picked is not None:
            session.record.pick_direction(*self.picked)
        self.bounce.clear()

    def show_live(self, frame: Frame, calibration: Calibration | None) -> None:
        """Record a live-view frame (no scan runs): the bounce-light monitor shows the live view from now
        on, its L_avg under ``calibration`` (none without one)."""
        if self.live is None or calibration is not self._live_calibration:
            self.live, self._live_calibration = LiveRecord(None), calibration
            self._live_albedo = calibration.sphere.albedo if calibration is not None else 0.0
            if calibration is not None:
                self._build_live_level(calibration, self.live)
        if not self.showing_live:
            self.showing_live, self._shown = True, {}
            self.bounce.clear()
        self.live.add(frame)

    def _build_live_level(self, calibration: Calibration, live: LiveRecord) -> None:
        def use(level: QuickLevel) -> None:
            live.level, live.pixels = level, int(level.weights.size)

        if self.tasks is None:
            use(quick_level(calibration))
        else:
            self.tasks.submit(lambda: quick_level(calibration), use)

    def pick_direction(self, row: float, col: float) -> None:
        """Follow the value at fisheye pixel (row, col) on the progress image."""
        self.picked = (round(row), round(col))
        if self.session is not None:
            self.session.record.pick_direction(*self.picked)
        self.redraw(final=True)

    def set_mode(self, mode: str) -> None:
        """The progress image's mode ("energy", "direction", ...); redrawn at once."""
        self.mode = mode
        self.redraw(final=True)

    def redraw(self, *, curves: bool = False, final: bool = False, plot: str | None = None) -> None:
        """Redraw from the scan record what changed since the last redraw (``final``: everything;
        ``curves``: the plot ``plot``, or all plots)."""
        if self.showing_live and self.live is not None:
            self._redraw_live(curves=curves, final=final, plot=plot)
            return
        if self.session is None:
            return
        record = self.session.record
        version = record.version
        if final:
            self._shown = {}
        if curves or final:
            key = f"curves-{plot}" if plot and not final else "curves"
            if self._shown.get(key) != version:
                self._shown[key] = version
                self._show_series(curves=True, plots=None if final else (plot,) if plot else None)
            if not final:
                return
        if self._shown.get("record") == version:
            return
        self._shown["record"] = version
        self._show_series(curves=False)
        picture = record.picture(self.mode)
        title = f"total reflected energy (L_avg, DN/s), {picture.which}"
        if self.mode == "direction":
            title = (
                f"value at fisheye pixel {record.picked} (DN/s), {picture.which}"
                if record.picked
                else "pick a direction on the fisheye"
            )
        if picture.earlier.any():
            title += "; blue: done in an earlier session"
        self.progress_image.update_image(picture.values, title=title, earlier=picture.earlier)

    def _redraw_live(self, *, curves: bool, final: bool, plot: str | None) -> None:
        assert self.live is not None
        key = "live-curves" if curves or final else "live-numbers"
        key += f"-{plot}" if plot and not final else ""
        if self._shown.get(key) == self.live.version:
            return
        self._shown[key] = self.live.version
        chosen = None if final or not plot else (plot,)
        self._draw(self.live.series(), self._live_albedo, None, curves=curves or final, plots=chosen)

    def _show_series(self, *, curves: bool, plots: tuple[str, ...] | None = None) -> None:
        assert self.session is not None
        record = self.session.record
        passes = record.exposures if record.bracket == "pass" else None
        albedo = self.session.setup.calibration.sphere.albedo
        self._draw(record.series(), albedo, passes, curves=curves, plots=plots)

    def _draw(
        self,
        series: ScanSeries,
        rho: float | Sequence[float],
        passes: int | None,
        *,
        curves: bool,
        plots: tuple[str, ...] | None,
    ) -> None:
        self.bounce.update_series(
            frame=series.frame,
            l_avg=series.l_avg,
            saturated=series.saturated,
            fps=series.fps,
            dropped=series.dropped,
            rho=rho,
            curves=curves,
            plots=plots,
            exposure=series.exposure,
            exposure_index=series.exposure_index,
            passes=passes,
        )
