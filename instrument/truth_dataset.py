"""The simulator's ground truth along a dataset's own rays.

``truth_dataset`` asks the instrument plugin that made a simulated dataset for its ground truth
(``PluginSpec.extras["truth"]``) and renders the scene along the dataset's rays: the view along the rays,
``(R, C, 3)`` in the environment's radiance units, times ``2 ** exposure_ev``, comparable pixel for pixel
with ``relight_dataset``'s.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dualstage.processing.errors import InputError

from .dataset import Dataset
from .dataset_verify import reading, refuse_damaged
from .environment import Environment, EnvironmentMap
from .plugin import PluginKind
from .registry import PluginRegistry
from .relight_dataset import environment_of, exposure_scale

FloatArray = NDArray[np.float64]
Progress = Callable[[int, int], None]


class TruthRenderer(Protocol):
    """What ``extras["truth"](description)`` returns."""

    def render(self, origins: FloatArray, directions: FloatArray, environment: Environment) -> FloatArray:
        """Radiance ``(P, 3)`` seen along rays ``(P, 3)`` under ``environment``."""
        ...


def truth_renderer(dataset: Dataset, registry: PluginRegistry | None = None) -> TruthRenderer:
    """The ground truth of a simulated dataset from its instrument plugin; InputError for a real one."""
    recorded = dataset.instrument.get("plugins", {}).get("instrument", {})
    name = recorded.get("name") if isinstance(recorded, dict) else None
    if not name:
        raise InputError(
            f"{dataset.path}: not a simulated dataset (it names no instrument plugin): it has no ground truth"
        )
    spec = (registry or PluginRegistry()).spec(str(name), PluginKind.INSTRUMENT)
    truth = spec.extras.get("truth")
    if truth is None:
        raise InputError(
            f"{dataset.path}: instrument plugin {name!r} offers no ground truth (only simulators do)"
        )
    renderer: TruthRenderer = truth(dataset.instrument)
    return renderer


def truth_dataset(
    path: str | os.PathLike[str],
    environment: str | os.PathLike[str] | EnvironmentMap,
    *,
    rotation: ArrayLike | None = None,
    exposure_ev: float = 0.0,
    progress: Progress | None = None,
    registry: PluginRegistry | None = None,
) -> FloatArray:
    """The simulator's ground truth along the dataset's rays under ``environment``, shape (R, C, 3).

    Rendered row by row of scan pixels (``progress(done, total)`` in rows), times ``2 ** exposure_ev``.
    """
    scale = exposure_scale(exposure_ev)
    dataset = Dataset.open(Path(path))
    renderer = truth_renderer(dataset, registry)
    env = environment_of(environment, rotation)
    refuse_damaged(dataset.path, ("rays/",), quick=True)  # a deleted chunk would read as zeros
    with reading(dataset.path, ("rays/",)):
        origins, directions = (np.asarray(a, dtype=np.float64) for a in dataset.rays())
    rows, cols = origins.shape[:2]
    out = np.zeros((rows, cols, 3))
    for r in range(rows):
        out[r] = renderer.render(origins[r], directions[r], env)
        if progress is not None:
            progress(r + 1, rows)
    return out * scale
