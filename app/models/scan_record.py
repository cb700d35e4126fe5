"""What the monitors show of a running scan, gathered from the runner's events (Qt-free).

``add(event)`` runs in the scan thread for every frame and must stay cheap: it appends the bounce-light
series and fills the progress image. The GUI thread takes copies (``series``, ``progress_image``) a few
times a second. Everything is guarded by one lock held for microseconds.

Progress image, per scan pixel (row, col): in ``energy`` mode the frame's quick ``L_avg`` (DN/s, the
solid-angle mean of (raw - black)/t over the sphere, proportional to the total light the object sends to
the wall); in ``direction`` mode the value (mean of channels, DN/s) of one fisheye pixel, the lighting
direction picked on the fisheye monitor. Of an HDR bracket the longest exposure that is not saturated
wins (the best signal to noise); if every exposure is saturated, the least saturated one.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dualstage.instrument.engine.events import RunEvent

#: A frame counts as saturated for the progress image when more than this fraction of its samples is.
SATURATED_FRACTION = 1e-4


@dataclass(frozen=True)
class ScanSeries:
    """The bounce-light monitor's data, one entry per frame in acquisition order.

    frame (N,) frame number in this session; l_avg (N, 3) DN/s; saturated (N,) fraction of samples;
    fps (N,) the runner's rate; dropped (N,) cumulative frames lost and taken again; exposure (N,) s.
    """

    frame: NDArray[np.int64]
    l_avg: NDArray[np.float64]
    saturated: NDArray[np.float64]
    fps: NDArray[np.float64]
    dropped: NDArray[np.int64]
    exposure: NDArray[np.float64]


class _BestOfBracket:
    """Per scan pixel: the value of the best exposure so far (see the module docstring)."""

    def __init__(self, rows: int, cols: int) -> None:
        self.value = np.full((rows, cols), np.nan)
        self.exposure = np.zeros((rows, cols))
        self.saturated = np.full((rows, cols), np.inf)

    def offer(self, row: int, col: int, value: float, exposure: float, saturated: float) -> None:
        ok, best_ok = saturated <= SATURATED_FRACTION, self.saturated[row, col] <= SATURATED_FRACTION
        if (ok and (not best_ok or exposure > self.exposure[row, col])) or (
            not ok and not best_ok and saturated < self.saturated[row, col]
        ):
            self.value[row, col] = value
            self.exposure[row, col] = exposure
            self.saturated[row, col] = saturated


class ScanRecord:
    """The series and progress images of one scan of ``rows`` x ``cols`` scan pixels.

    ``black_dn`` and ``saturation_dn`` are the camera's black level and the raw value counted as saturated.
    """

    def __init__(self, rows: int, cols: int, *, black_dn: float, saturation_dn: float) -> None:
        self.rows, self.cols = rows, cols
        self.black_dn, self.saturation_dn = float(black_dn), float(saturation_dn)
        self._lock = threading.Lock()
        self._n = 0
        self._frame = np.zeros(1024, dtype=np.int64)
        self._values = np.zeros((1024, 7))  # l_avg (3), saturated, fps, dropped, exposure
        self._dropped = 0
        self._energy = _BestOfBracket(rows, cols)
        self._direction = _BestOfBracket(rows, cols)
        self._picked: tuple[int, int] | None = None
        self.version = 0  # bumped on every change: the GUI redraws only when it moved

    # --- scan thread ------------------------------------------------------------------------------
    def add(self, event: RunEvent) -> None:
        """Record one frame event (events without a frame are ignored)."""
        frame, pixel = event.frame, event.pixel
        if frame is None or pixel is None:
            return
        _, row, col = pixel
        exposure = float(frame.meta.exposure)
        saturated = float(np.float32(event.saturated or 0.0))  # as the dataset's telemetry stores it
        l_avg = event.l_avg or (np.nan, np.nan, np.nan)
        with self._lock:
            picked = self._picked
        direction_value = None
        if picked is not None:
            raw = frame.image[picked].astype(np.float64).reshape(-1)
            direction_value = float(np.mean(raw) - self.black_dn) / exposure
            pixel_saturated = 1.0 if float(raw.max()) >= self.saturation_dn else 0.0
        with self._lock:
            if self._n == len(self._frame):
                self._frame = np.concatenate([self._frame, np.zeros_like(self._frame)])
                self._values = np.concatenate([self._values, np.zeros_like(self._values)])
            self._dropped += event.retakes
            self._frame[self._n] = self._n
            self._values[self._n] = (*l_avg, saturated, event.frames_per_second, self._dropped, exposure)
            self._n += 1
            self._energy.offer(row, col, float(np.mean(l_avg)), exposure, saturated)
            if direction_value is not None and picked == self._picked:
                self._direction.offer(row, col, direction_value, exposure, pixel_saturated)
            self.version += 1

    # --- GUI thread -------------------------------------------------------------------------------
    def pick_direction(self, row: int, col: int) -> None:
        """Follow fisheye pixel (row, col) from now on; the direction image starts again (frames already
        taken are in the dataset, not in memory)."""
        with self._lock:
            self._picked = (int(row), int(col))
            self._direction = _BestOfBracket(self.rows, self.cols)
            self.version += 1

    @property
    def picked(self) -> tuple[int, int] | None:
        with self._lock:
            return self._picked

    def seed_energy(
        self,
        l_avg: NDArray[np.float64],
        exposure: NDArray[np.float64],
        saturated: NDArray[np.float64],
        done: NDArray[np.bool_],
    ) -> None:
        """Fill the energy image from a dataset's telemetry (a resumed scan): arrays (E, rows, cols[, 3]),
        ``done`` (E, rows, cols) marks the frames that were written."""
        with self._lock:
            for e, i, j in zip(*np.nonzero(done), strict=True):
                self._energy.offer(
                    int(i),
                    int(j),
                    float(np.mean(l_avg[e, i, j])),
                    float(exposure[e, i, j]),
                    float(saturated[e, i, j]),
                )
            self.version += 1

    def series(self) -> ScanSeries:
        with self._lock:
            n = self._n
            values = self._values[:n].copy()
            frame = self._frame[:n].copy()
        return ScanSeries(
            frame=frame,
            l_avg=values[:, :3],
            saturated=values[:, 3],
            fps=values[:, 4],
            dropped=values[:, 5].astype(np.int64),
            exposure=values[:, 6],
        )

    def progress_image(self, mode: str) -> NDArray[np.float64]:
        """(rows, cols) values for ``mode`` ``"energy"`` or ``"direction"``; NaN where nothing is in yet."""
        if mode not in ("energy", "direction"):
            raise ValueError(f"progress image mode must be 'energy' or 'direction', not {mode!r}")
        with self._lock:
            return (self._energy if mode == "energy" else self._direction).value.copy()

    @property
    def frames(self) -> int:
        with self._lock:
            return self._n
