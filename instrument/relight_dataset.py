"""Relit images of a processed dataset.

``relight_dataset`` sums every reflectance function of ``field/`` against the environment resampled into the
calibration's fisheye (docs/radiometry.md, "Relighting"), block by block of scan pixels, so a field larger
than memory streams through once. It returns the view along the rays, ``(R, C, 3)`` in the environment's
radiance units, times ``2 ** exposure_ev``; ``truth_dataset`` (``truth_dataset.py``) renders the same view
from a simulator's ground truth.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from numpy.typing import ArrayLike, NDArray

from dualstage.processing.errors import InputError
from dualstage.processing.fisheye import FisheyeCalibration
from dualstage.processing.relight import relight_with_lighting

from .calibration import calibration_from_dict
from .dataset import Dataset
from .dataset_info import field_state, missing_field_error
from .dataset_verify import reading, refuse_damaged
from .environment import EnvironmentMap
from .field_kernel import field_array
from .spot_choices import Background, BackgroundAt, Delta
from .spot_lighting import SpotLighting

FloatArray = NDArray[np.float64]
Progress = Callable[[int, int], None]

#: The arrays a relighting reads.
FIELD = ("field/reflectance", "field/texels", "field/solid_angle")


def environment_of(environment: str | os.PathLike[str] | EnvironmentMap, rotation: ArrayLike | None) -> Any:
    if isinstance(environment, EnvironmentMap):
        if rotation is not None:
            raise InputError("rotation: give it to the EnvironmentMap, or give a file or builtin:NAME")
        return environment
    return EnvironmentMap.load(environment, rotation=rotation)


def exposure_scale(exposure_ev: float) -> float:
    if not math.isfinite(exposure_ev):
        raise InputError(f"exposure: must be a finite number of EV, got {exposure_ev!r}")
    return float(2.0**exposure_ev)


def field_fisheye(dataset: Dataset) -> FisheyeCalibration:
    """The fisheye the field was processed in (its attributes' calibration); InputError if unprocessed."""
    if field_state(dataset.path) != "processed":
        raise missing_field_error(dataset)
    refuse_damaged(dataset.path, FIELD, quick=True)  # a changed byte: when its chunk is read (reading)
    root = zarr.open_group(os.fspath(dataset.path), mode="r")
    calibration = root["field"].attrs.get("calibration")
    if not isinstance(calibration, dict):
        raise InputError(f"{dataset.path}: field: the calibration it was made with is missing")
    return calibration_from_dict(
        calibration, source=f"{dataset.path}: field calibration"
    ).fisheye_calibration()


def relight_dataset(
    path: str | os.PathLike[str],
    environment: str | os.PathLike[str] | EnvironmentMap,
    *,
    rotation: ArrayLike | None = None,
    exposure_ev: float = 0.0,
    progress: Progress | None = None,
    background: Background = "blurred",
    background_at: BackgroundAt = "infinity",
    delta: Delta = "blurred",
) -> FloatArray:
    """The dataset's field relit under ``environment`` (a file, ``builtin:NAME`` or an ``EnvironmentMap``).

    ``background`` (``"blurred"``, ``"sharp"``, ``"none"``), ``background_at`` and ``delta``
    (``"blurred"``, ``"sharp"``, ``"seen"``): what becomes of the transmitted beam and of mirror and glass
    spots (``spot_lighting``; anything but blurred needs the ``spots/`` that ``process`` writes).

    Returns
    -------
    ndarray of float64, shape (R, C, 3)
        Relit pixels, row 0 at the top, in the environment's radiance units times ``2 ** exposure_ev``.
    """
    env = environment_of(environment, rotation)  # a map given as an object carries its own rotation
    frames = relight_dataset_frames(
        path,
        env,
        [None],
        exposure_ev=exposure_ev,
        progress=progress,
        background=background,
        background_at=background_at,
        delta=delta,
    )
    return np.asarray(frames[0])


def relight_dataset_frames(
    path: str | os.PathLike[str],
    environment: str | os.PathLike[str] | EnvironmentMap,
    rotations: Sequence[ArrayLike | None],
    *,
    exposure_ev: float = 0.0,
    progress: Progress | None = None,
    background: Background = "blurred",
    background_at: BackgroundAt = "infinity",
    delta: Delta = "blurred",
) -> FloatArray:
    """The field relit under ``environment`` turned by each of ``rotations`` (3 x 3, or None: as loaded,
    composed after a map's own rotation), shape (E, R, C, 3), as ``relight_dataset`` for each; the field is
    read once for all of them (an animation's batch). ``progress(done, total)`` counts field blocks.
    """
    scale = exposure_scale(exposure_ev)
    if not rotations:
        raise InputError("rotations: at least one is needed")
    dataset = Dataset.open(Path(path))
    calib = field_fisheye(dataset)
    base = environment_of(environment, None)
    store = os.fspath(dataset.path)
    spots = SpotLighting.load(dataset, calib, background=background, background_at=background_at, delta=delta)
    with reading(dataset.path, FIELD):
        texels = np.asarray(field_array(store, "texels")[:])
        omega = np.asarray(field_array(store, "solid_angle")[:], dtype=np.float64)
        environments = [base if rotation is None else base.rotated(rotation) for rotation in rotations]
        lighting = np.stack(
            [env.fisheye_radiance(calib)[texels[:, 0], texels[:, 1]] * omega[:, None] for env in environments]
        )
        field = field_array(store, "reflectance")
        rows, cols, n, _ = field.shape
        br, bc = field.chunks[:2]
        out = np.zeros((len(rotations), rows, cols, 3))
        blocks = [(r, c) for r in range(0, rows, br) for c in range(0, cols, bc)]
        for done, (r, c) in enumerate(blocks, start=1):
            block = np.asarray(field[r : r + br, c : c + bc])  # one chunk: decompressed once for every frame
            h, w = block.shape[:2]
            flat = block.reshape(h * w, n, 3)
            relit = relight_with_lighting(flat, lighting)
            if spots is not None:
                spots.correct(relit, flat, lighting, environments, (slice(r, r + h), slice(c, c + w)))
            out[:, r : r + h, c : c + w] = relit.reshape(len(rotations), h, w, 3)
            if progress is not None:
                progress(done, len(blocks))
    return out * scale
