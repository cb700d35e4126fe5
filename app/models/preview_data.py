"""What the relighting window reads from a dataset (no Qt): the preview cache, and from the scan's rays the
view's direction and which scan pixels see the object.

Where ``process`` measured the matte (``spots/``, docs/radiometry.md), it says which scan pixels see the
object (``foreground``: alpha > 0) and by how much (``coverage``: alpha), and the pixels whose whole beam
passed the object (alpha 0) show the environment at full resolution along their rays
(``background_rays``), as ``dualstage render --background sharp`` does. Without a matte (a dataset
processed before it existed), a ray that passes farther than the calibration's ``sphere.object_radius``
from the centre misses the object and sees the environment past it (``foreground`` False there); with no
object radius entered, every pixel counts as the object's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from dualstage.instrument.dataset import Dataset
from dualstage.instrument.dataset_verify import refuse_damaged
from dualstage.instrument.preview_cache import load_preview
from dualstage.instrument.spot_lighting import dataset_alpha, spots_state
from dualstage.processing.fisheye import FisheyeCalibration
from dualstage.processing.preview_transport import PreviewTransport


@dataclass(frozen=True)
class PreviewData:
    """The renderer's inputs (``instrument.preview_cache.PreviewCache``) and the view's geometry:
    ``view_direction`` (3,), the mean ray direction; ``foreground`` (R, C) bool; ``coverage`` (R, C)
    float32 0..1; ``background_rays`` (R, C, 3) unit ray directions, NaN where the object covers any of
    the beam, or None without a matte; ``has_matte``: the dataset's ``spots/`` is current."""

    transport: PreviewTransport
    texels: NDArray[np.int32]
    solid_angle: NDArray[np.float64]
    fisheye: FisheyeCalibration
    view_direction: NDArray[np.float64]
    foreground: NDArray[np.bool_]
    coverage: NDArray[np.float32]
    background_rays: NDArray[np.float64] | None
    has_matte: bool


def ray_miss_distance(origins: NDArray[np.float64], directions: NDArray[np.float64]) -> NDArray[np.float64]:
    """How close each ray (origins, unit directions, (..., 3)) passes to the sphere centre, sphere radii."""
    along = np.einsum("...i,...i->...", origins, directions)
    closest = origins - along[..., None] * directions
    return np.asarray(np.linalg.norm(closest, axis=-1))


def load_preview_data(path: Path) -> PreviewData:
    """Read ``path``'s preview cache and rays; ``InputError`` (naming the dataset) if there is no cache."""
    cache = load_preview(path)
    refuse_damaged(Path(path), ("rays/",), quick=False)  # one small chunk each: checked whole
    dataset = Dataset.open(path)
    origins, directions = dataset.rays()
    mean = directions.reshape(-1, 3).mean(axis=0)
    view = mean / np.linalg.norm(mean)
    unit = directions / np.linalg.norm(directions, axis=-1, keepdims=True)
    has_matte = spots_state(dataset) == "current"
    rays: NDArray[np.float64] | None = None
    if has_matte:
        coverage = dataset_alpha(dataset)
        passed = coverage == 0.0
        foreground = ~passed
        rays = np.where(passed[..., None], unit, np.nan)
    else:
        radius = float(dataset.calibration.get("sphere", {}).get("object_radius", 0.0))
        foreground = (
            ray_miss_distance(origins, directions) < radius
            if radius > 0
            else np.ones(origins.shape[:2], bool)
        )
        coverage = foreground.astype(np.float32)
    return PreviewData(
        cache.transport,
        cache.texels,
        cache.solid_angle,
        cache.fisheye,
        view,
        foreground,
        coverage,
        rays,
        has_matte,
    )
