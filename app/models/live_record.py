"""The bounce-light monitor's data from the live view, when no scan runs (Qt-free).

The live view's frames reach the display a few tens a second; each one's quick ``L_avg`` (DN/s, the
solid-angle mean of (raw - black)/t over the sphere, as the scan's telemetry has it) takes ~0.2 ms at
384 x 384. The series keeps the newest ``LIVE_FRAMES`` frames, numbered from the first live frame.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from dualstage.instrument.devices import Frame

from .scan_record import ScanSeries

#: Live frames kept: half a minute at the display's 20 frames/s.
LIVE_FRAMES = 600
#: A frame's quick L_avg (DN/s per channel), as ``instrument/plans/raster_scan.QuickLevel`` computes it.
Level = Callable[[Frame], NDArray[np.float32]]


class LiveRecord:
    """The newest live frames' L_avg, saturated fraction, rate and exposure, as a ``ScanSeries``.

    ``level`` is None without a calibration, or when its image circle is not of the frames' size: the
    series then has NaN for L_avg and the rest as measured. ``clock`` (s) times the frames' arrival.
    """

    def __init__(
        self,
        level: Level | None,
        *,
        pixels: int | None = None,
        capacity: int = LIVE_FRAMES,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.level, self.pixels, self.capacity, self.clock = level, pixels, int(capacity), clock
        self._rows: list[tuple[int, float, float, float, float, float, float]] = []
        self._count = 0
        self._times: list[float] = []
        self.version = 0

    def add(self, frame: Frame) -> None:
        """Record one live frame (shape (H, W, C))."""
        height, width = frame.image.shape[:2]
        l_avg = (np.nan, np.nan, np.nan)
        if self.level is not None and (self.pixels is None or self.pixels == height * width):
            values = np.asarray(self.level(frame), dtype=np.float64).reshape(-1)
            l_avg = (float(values[0]), float(values[min(1, values.size - 1)]), float(values[-1]))
        self._times = [*self._times[-63:], self.clock()]
        span = self._times[-1] - self._times[0]
        fps = (len(self._times) - 1) / span if span > 0 else 0.0
        meta = frame.meta
        self._rows.append((self._count, *l_avg, float(meta.saturated_fraction), fps, float(meta.exposure)))
        self._count += 1
        del self._rows[: max(0, len(self._rows) - self.capacity)]
        self.version += 1

    @property
    def frames(self) -> int:
        """Live frames recorded so far (also those no longer kept)."""
        return self._count

    def series(self) -> ScanSeries:
        table = np.array(self._rows, dtype=np.float64).reshape(-1, 7)
        n = table.shape[0]
        return ScanSeries(
            frame=table[:, 0].astype(np.int64),
            l_avg=table[:, 1:4],
            saturated=table[:, 4],
            fps=table[:, 5],
            dropped=np.zeros(n, dtype=np.int64),  # the live view shows the newest frame: none is retaken
            exposure=table[:, 6],
            exposure_index=np.zeros(n, dtype=np.int64),
        )
