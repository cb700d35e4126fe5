"""What the monitors show of a running scan, gathered from the runner's events (Qt-free).

``add(event)`` runs in the scan thread for every frame and must stay cheap: it appends the bounce-light
series and fills the progress image. The GUI thread takes copies (``series``, ``progress_image``) a few
times a second. Everything is guarded by one lock held for microseconds.

Progress image, per scan pixel (row, col): in ``energy`` mode the frame's quick ``L_avg`` (DN/s, the
solid-angle mean of (raw - black)/t over the sphere, proportional to the total light the object sends to
the wall); in ``direction`` mode the value (mean of channels, DN/s) of one fisheye pixel, the lighting
direction picked on the fisheye monitor. Of an HDR bracket the longest exposure that is not saturated
wins (the best signal to noise); if every exposure is saturated, the least saturated one. Each exposure's
values are also kept as a layer of their own: while a ``bracket = "pass"`` scan runs, the monitors show
the pass in progress (``picture``), so no picture mixes passes. Scan pixels written in an earlier session
of a resumed scan are marked as such (``seed_energy``): the energy is read back from the telemetry, the
picked direction's value is not (its frames are on disk, not in memory).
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
    fps (N,) the runner's rate; dropped (N,) cumulative frames lost and taken again; exposure (N,) s;
    exposure_index (N,) which of the plan's exposures (0-based: the pass, for ``bracket = "pass"``).
    """

    frame: NDArray[np.int64]
    l_avg: NDArray[np.float64]
    saturated: NDArray[np.float64]
    fps: NDArray[np.float64]
    dropped: NDArray[np.int64]
    exposure: NDArray[np.float64]
    exposure_index: NDArray[np.int64]


@dataclass(frozen=True)
class ProgressPicture:
    """What the progress image shows: ``values`` (rows, cols), NaN where nothing is in memory;
    ``earlier`` (rows, cols) True where the scan pixel was written in an earlier session; ``layer`` the
    exposure index shown (None: the best of the bracket); ``which`` says so in words."""

    values: NDArray[np.float64]
    earlier: NDArray[np.bool_]
    layer: int | None
    which: str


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

    ``black_dn`` and ``saturation_dn`` are the camera's black level and the raw value counted as saturated;
    ``exposures`` how many exposures the plan brackets, ``bracket`` its order (``"pass"`` or ``"point"``).
    """

    def __init__(
        self,
        rows: int,
        cols: int,
        *,
        black_dn: float,
        saturation_dn: float,
        exposures: int = 1,
        bracket: str = "point",
    ) -> None:
        self.rows, self.cols = rows, cols
        self.black_dn, self.saturation_dn = float(black_dn), float(saturation_dn)
        self.exposures, self.bracket = int(exposures), bracket
        self._lock = threading.Lock()
        self._n = 0
        self._frame = np.zeros(1024, dtype=np.int64)
        self._values = np.zeros((1024, 8))  # l_avg (3), saturated, fps, dropped, exposure, exposure index
        self._dropped = 0
        self._energy = _BestOfBracket(rows, cols)
        self._direction = _BestOfBracket(rows, cols)
        layers = (self.exposures, rows, cols)
        self._energy_layers = np.full(layers, np.nan)
        self._direction_layers = np.full(layers, np.nan)
        self._earlier = np.zeros(layers, dtype=bool)
        self._current: int | None = None  # the exposure index of the newest frame
        self._picked: tuple[int, int] | None = None
        self.version = 0  # bumped on every change: the GUI redraws only when it moved

    # --- scan thread ------------------------------------------------------------------------------
    def add(self, event: RunEvent) -> None:
        """Record one frame event (events without a frame are ignored)."""
        frame, pixel = event.frame, event.pixel
        if frame is None or pixel is None:
            return
        e, row, col = pixel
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
            self._values[self._n] = (*l_avg, saturated, event.frames_per_second, self._dropped, exposure, e)
            self._n += 1
            energy = float(np.mean(l_avg))
            self._energy.offer(row, col, energy, exposure, saturated)
            self._current = e
            if e < self.exposures:
                self._energy_layers[e, row, col] = energy
            if direction_value is not None and picked == self._picked:
                self._direction.offer(row, col, direction_value, exposure, pixel_saturated)
                if e < self.exposures:
                    self._direction_layers[e, row, col] = direction_value
            self.version += 1

    # --- GUI thread -------------------------------------------------------------------------------
    def pick_direction(self, row: int, col: int) -> None:
        """Follow fisheye pixel (row, col) from now on; the direction image starts again (frames already
        taken are in the dataset, not in memory)."""
        with self._lock:
            self._picked = (int(row), int(col))
            self._direction = _BestOfBracket(self.rows, self.cols)
            self._direction_layers[...] = np.nan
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
        ``done`` (E, rows, cols) marks the frames that were written; they count as done in an earlier
        session (``picture``)."""
        with self._lock:
            for e, i, j in zip(*np.nonzero(done), strict=True):
                energy = float(np.mean(l_avg[e, i, j]))
                self._energy.offer(
                    int(i), int(j), energy, float(exposure[e, i, j]), float(saturated[e, i, j])
                )
                if e < self.exposures:
                    self._energy_layers[e, i, j] = energy
                    self._earlier[e, i, j] = True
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
            exposure_index=values[:, 7].astype(np.int64),
        )

    def progress_image(self, mode: str) -> NDArray[np.float64]:
        """(rows, cols) values for ``mode`` ``"energy"`` or ``"direction"``; NaN where nothing is in yet."""
        if mode not in ("energy", "direction"):
            raise ValueError(f"progress image mode must be 'energy' or 'direction', not {mode!r}")
        with self._lock:
            return (self._energy if mode == "energy" else self._direction).value.copy()

    def picture(self, mode: str) -> ProgressPicture:
        """What the progress image shows in ``mode`` (``"energy"`` or ``"direction"``): while a
        ``bracket = "pass"`` scan is under way, the pass in progress alone (a pass of another exposure
        clips or drowns in noise where this one does not: mixed, the picture shows seams); once every
        frame is in, and for ``bracket = "point"``, the best exposure of the bracket."""
        best = self.progress_image(mode)
        with self._lock:
            layers = self._energy_layers if mode == "energy" else self._direction_layers
            earlier = self._earlier.copy()
            current = self._current
            complete = bool((np.isfinite(self._energy_layers) | earlier).all())
            in_pass = self.bracket == "pass" and self.exposures > 1 and not complete
            values = layers[current].copy() if in_pass and current is not None else None
        if values is None or current is None:
            done_before = np.asarray(earlier.any(axis=0), dtype=np.bool_)
            return ProgressPicture(best, done_before, None, "best exposure of the bracket")
        which = f"pass {current + 1} of {self.exposures}"
        return ProgressPicture(values, earlier[current], current, which)

    @property
    def frames(self) -> int:
        with self._lock:
            return self._n
