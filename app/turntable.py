"""A turntable animation of a relit dataset: the environment turned about +z through a full circle.

Every frame is an exact relight (``relight_dataset_frames``), rendered in batches so the field is read once
per batch rather than once per frame. Output by the file name: ``NAME.mp4``
(8-bit sRGB after the exposure, through OpenCV's MPEG-4 writer; a small scan is enlarged by whole pixels
to at least ``MIN_VIDEO_SIDE`` and padded to even sides, which the codec needs), or a numbered sequence
``NAME_%04d.exr`` (linear radiance) / ``NAME_%04d.png`` (8-bit sRGB). Used by ``dualstage render
--turntable`` and the preview window's export.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from dualstage.instrument.environment import EnvironmentMap
from dualstage.instrument.image_files import write_image
from dualstage.instrument.relight_dataset import relight_dataset_frames
from dualstage.processing import tonemap
from dualstage.processing.errors import InputError
from dualstage.processing.rotation import euler_to_matrix

FloatArray = NDArray[np.float64]
#: ``progress(frames_done, frames_total)``.
Progress = Callable[[int, int], None]
SEQUENCE_SUFFIXES = (".exr", ".png")
MIN_VIDEO_SIDE = 256  # pixels: the shorter side of a video frame; players scale tiny videos badly


def video_frame(rgb: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """``rgb`` (H, W, 3) enlarged by a whole factor to a shorter side of at least ``MIN_VIDEO_SIDE`` and
    padded (edge pixels repeated) to even sides."""
    factor = max(1, math.ceil(MIN_VIDEO_SIDE / min(rgb.shape[:2])))
    big = np.repeat(np.repeat(rgb, factor, axis=0), factor, axis=1)
    pad = ((0, big.shape[0] % 2), (0, big.shape[1] % 2), (0, 0))
    return np.ascontiguousarray(np.pad(big, pad, mode="edge"))


def turntable_rotations(frames: int, *, start: FloatArray | None = None) -> list[FloatArray]:
    """``frames`` rotations (3, 3) evenly spaced through 360 degrees of yaw (about +z), each applied after
    ``start`` (the environment's pose at frame 0)."""
    if isinstance(frames, bool) or not isinstance(frames, int) or frames < 1:
        raise InputError(f"turntable: the number of frames must be a positive integer, got {frames!r}")
    first = np.eye(3) if start is None else np.asarray(start, dtype=np.float64)
    return [euler_to_matrix(2.0 * math.pi * k / frames) @ first for k in range(frames)]


def check_animation_output(path: Path) -> Path:
    """An ``.mp4`` file or a ``%d`` pattern ending in .exr or .png, in an existing folder."""
    suffix = path.suffix.lower()
    if suffix == ".mp4":
        pass
    elif suffix in SEQUENCE_SUFFIXES:
        try:
            path.name % 0
        except (TypeError, ValueError):
            raise InputError(
                f"--out {path}: an image sequence needs a frame number in its name, e.g. relit_%04d{suffix}"
            ) from None
    else:
        raise InputError(
            f"--out {path}: a turntable is written as .mp4 or as a sequence relit_%04d.exr / .png, "
            f"got suffix {path.suffix or '(none)'!r}"
        )
    if not path.parent.is_dir():
        raise InputError(f"--out {path}: the folder {path.parent} does not exist")
    return path


class _Writer:
    """Frames to an MP4 or an image sequence, one at a time."""

    def __init__(self, path: Path, fps: float, exposure_ev: float) -> None:
        self.path, self.fps, self.exposure_ev = path, fps, exposure_ev
        self.video: cv2.VideoWriter | None = None
        self.count = 0

    def add(self, image: FloatArray) -> None:
        if self.path.suffix.lower() == ".mp4":
            rgb = video_frame(tonemap.to_display_8bit(np.maximum(image, 0.0), exposure_ev=self.exposure_ev))
            if self.video is None:
                height, width = rgb.shape[:2]
                fourcc = cv2.VideoWriter.fourcc(*"mp4v")  # = cv2.VideoWriter_fourcc, which the stubs lack
                self.video = cv2.VideoWriter(str(self.path), fourcc, self.fps, (width, height))
                if not self.video.isOpened():
                    raise InputError(f"{self.path}: OpenCV could not open an MPEG-4 writer here")
            self.video.write(np.ascontiguousarray(rgb[..., ::-1]))
        else:
            frame = Path(str(self.path.parent / (self.path.name % self.count)))
            write_image(frame, image, exposure_ev=self.exposure_ev)
        self.count += 1

    def close(self) -> None:
        if self.video is not None:
            self.video.release()


def write_turntable(
    dataset: str | Path,
    environment: str | EnvironmentMap,
    out: Path,
    *,
    frames: int,
    start: FloatArray | None = None,
    exposure_ev: float = 0.0,
    fps: float = 24.0,
    batch: int = 12,
    progress: Progress | None = None,
    spots: Mapping[str, Any] | None = None,
) -> Path:
    """Render and write the turntable; returns ``out``. ``batch`` frames share one pass over the field.
    ``spots``: ``relight_dataset_frames``'s ``background``, ``background_at`` and ``delta`` (default:
    blurred)."""
    check_animation_output(out)
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"--fps: must be a positive number of frames per second, got {fps!r}")
    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
        raise InputError(f"--batch: must be a positive integer, got {batch!r}")
    env = environment if isinstance(environment, EnvironmentMap) else EnvironmentMap.load(environment)
    rotations = turntable_rotations(frames, start=start)
    writer = _Writer(out, fps, exposure_ev)
    try:
        for first in range(0, frames, batch):
            images = relight_dataset_frames(dataset, env, rotations[first : first + batch], **(spots or {}))
            for image in images:
                writer.add(image)
                if progress is not None:
                    progress(writer.count, frames)
    finally:
        writer.close()
    return out
