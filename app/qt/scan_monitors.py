"""The scan's record on the progress image and the bounce-light monitor: what changed, redrawn.

``QtScanMonitors`` keeps which version of the scan record (``models/scan_record.py``) each monitor last
showed, so a redraw costs nothing when no frame arrived, and it holds the progress image's mode and the
fisheye direction the operator picked (kept across scans).
"""

from __future__ import annotations

from ..models.scan_session import ScanSession
from .bounce_monitor import QtBounceMonitor
from .progress_image import QtProgressImage


class QtScanMonitors:
    """Draws ``session``'s record on ``bounce`` and ``progress_image`` (the views it is given)."""

    def __init__(self, bounce: QtBounceMonitor, progress_image: QtProgressImage) -> None:
        self.bounce, self.progress_image = bounce, progress_image
        self.session: ScanSession | None = None
        self.picked: tuple[int, int] | None = None
        self.mode = "energy"
        self._shown: dict[str, int] = {}

    def attach(self, session: ScanSession) -> None:
        """Show ``session`` from now on (a new scan): the monitors start empty."""
        self.session, self._shown = session, {}
        if self.picked is not None:
            session.record.pick_direction(*self.picked)
        self.bounce.clear()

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

    def _show_series(self, *, curves: bool, plots: tuple[str, ...] | None = None) -> None:
        assert self.session is not None
        record = self.session.record
        series = record.series()
        self.bounce.update_series(
            frame=series.frame,
            l_avg=series.l_avg,
            saturated=series.saturated,
            fps=series.fps,
            dropped=series.dropped,
            rho=self.session.setup.calibration.sphere.albedo,
            curves=curves,
            plots=plots,
            exposure=series.exposure,
            exposure_index=series.exposure_index,
            passes=record.exposures if record.bracket == "pass" else None,
        )
