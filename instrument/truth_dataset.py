"""The simulator's ground truth along a dataset's own rays.

``truth_dataset`` asks the instrument plugin that made a simulated dataset for its ground truth
(``PluginSpec.extras["truth"]``) and renders the scene along the dataset's rays: the view along the rays,
``(R, C, 3)`` in the environment's radiance units, times ``2 ** exposure_ev``, comparable pixel for pixel
with ``relight_dataset``'s.

Two optional abilities of a plugin's truth, which the virtual stage has (an InputError names a plugin that
lacks one): ``resolution="full"`` (the environment at the map's own resolution over the true laser beam,
not as the stage's fisheye resolves it; ``render``'s keywords ``resolution``, ``at`` and ``background``)
and ``truth_coverage``, the true share of each scan point's laser beam that meets the object, (R, C) 0..1:
the alpha matte a relit scan should recover.
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal, Protocol, cast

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


#: Where light leaves the scene: as the stage's fisheye resolves it, or at the map's own resolution.
Resolution = Literal["stage", "full"]
RESOLUTIONS: tuple[Resolution, ...] = ("stage", "full")
#: Where the environment is: on the sphere wall, as the stage measures it, or at infinity.
Placement = Literal["wall", "infinity"]
PLACEMENTS: tuple[Placement, ...] = ("wall", "infinity")
#: ``truth_dataset``'s keywords that every plugin's truth renders as it is (nothing asked of it).
RENDER_DEFAULTS: dict[str, Any] = {"resolution": "stage", "at": "wall", "background": True}


class TruthRenderer(Protocol):
    """What ``extras["truth"](description)`` returns."""

    def render(self, origins: FloatArray, directions: FloatArray, environment: Environment) -> FloatArray:
        """Radiance ``(P, 3)`` seen along rays ``(P, 3)`` under ``environment``."""
        ...


class FullResolutionTruth(Protocol):
    """A truth that also renders at the environment's own resolution (optional)."""

    def render(
        self,
        origins: FloatArray,
        directions: FloatArray,
        environment: Environment,
        *,
        resolution: Resolution = "stage",
        at: Placement = "wall",
        background: bool = True,
    ) -> FloatArray:
        """Radiance ``(P, 3)``; ``background=False``: the object alone over black, premultiplied."""
        ...


class CoverageTruth(Protocol):
    """A truth that knows how much of each laser beam meets the object (optional)."""

    def coverage(self, origins: FloatArray, directions: FloatArray) -> FloatArray:
        """Share ``(P,)``, 0..1, of the beams along rays ``(P, 3)`` whose first hit is an object."""
        ...


def _plugin_name(dataset: Dataset) -> str:
    recorded = dataset.instrument.get("plugins", {}).get("instrument", {})
    name = recorded.get("name") if isinstance(recorded, dict) else None
    return str(name) if name else ""


def _takes(method: Callable[..., object], keyword: str) -> bool:
    parameters = inspect.signature(method).parameters.values()
    return any(p.name == keyword or p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters)


def truth_renderer(dataset: Dataset, registry: PluginRegistry | None = None) -> TruthRenderer:
    """The ground truth of a simulated dataset from its instrument plugin; InputError for a real one."""
    name = _plugin_name(dataset)
    if not name:
        raise InputError(
            f"{dataset.path}: not a simulated dataset (it names no instrument plugin): it has no ground truth"
        )
    spec = (registry or PluginRegistry()).spec(name, PluginKind.INSTRUMENT)
    truth = spec.extras.get("truth")
    if truth is None:
        raise InputError(
            f"{dataset.path}: instrument plugin {name!r} offers no ground truth (only simulators do)"
        )
    renderer: TruthRenderer = truth(dataset.instrument)
    return renderer


def _rays(dataset: Dataset) -> tuple[FloatArray, FloatArray]:
    refuse_damaged(dataset.path, ("rays/",), quick=True)  # a deleted chunk would read as zeros
    with reading(dataset.path, ("rays/",)):
        origins, directions = (np.asarray(a, dtype=np.float64) for a in dataset.rays())
    return origins, directions


def truth_dataset(
    path: str | os.PathLike[str],
    environment: str | os.PathLike[str] | EnvironmentMap,
    *,
    rotation: ArrayLike | None = None,
    exposure_ev: float = 0.0,
    progress: Progress | None = None,
    registry: PluginRegistry | None = None,
    resolution: Resolution = "stage",
    at: Placement = "wall",
    background: bool = True,
) -> FloatArray:
    """The simulator's ground truth along the dataset's rays under ``environment``, shape (R, C, 3).

    Rendered row by row of scan pixels (``progress(done, total)`` in rows), times ``2 ** exposure_ev``.
    ``resolution``: ``"stage"`` (default) where light leaves the scene as the stage's fisheye resolves it,
    ``"full"`` at the map's own resolution over the true beam's footprint; ``at``: the environment on the
    wall (default) or at infinity; ``background=False``: the object alone over black, premultiplied by the
    beam's coverage (``truth_coverage``). Anything but the defaults needs a plugin whose truth offers it.
    """
    if resolution not in RESOLUTIONS:
        raise InputError(f"resolution: expected one of {', '.join(RESOLUTIONS)}, got {resolution!r}")
    if at not in PLACEMENTS:
        raise InputError(f"at: expected one of {', '.join(PLACEMENTS)}, got {at!r}")
    scale = exposure_scale(exposure_ev)
    dataset = Dataset.open(Path(path))
    renderer = truth_renderer(dataset, registry)
    asked: dict[str, Any] = {"resolution": resolution, "at": at, "background": background}
    options = {k: v for k, v in asked.items() if v != RENDER_DEFAULTS[k]}
    for keyword, value in options.items():
        if not _takes(renderer.render, keyword):
            raise InputError(
                f"{dataset.path}: the ground truth of instrument plugin {_plugin_name(dataset)!r} "
                f"cannot render with {keyword}={value!r}"
            )
    full = cast(FullResolutionTruth, renderer)  # only called with keywords it was seen to take
    env = environment_of(environment, rotation)
    origins, directions = _rays(dataset)
    rows, cols = origins.shape[:2]
    out = np.zeros((rows, cols, 3))
    for r in range(rows):
        out[r] = full.render(origins[r], directions[r], env, **options)
        if progress is not None:
            progress(r + 1, rows)
    return out * scale


def truth_coverage(
    path: str | os.PathLike[str],
    *,
    progress: Progress | None = None,
    registry: PluginRegistry | None = None,
) -> FloatArray:
    """The true beam coverage of each of the dataset's scan points, (R, C) in 0..1: the share of the laser
    beam's power that meets an object (0: all of it reaches the wall directly). ``progress`` in rows."""
    dataset = Dataset.open(Path(path))
    renderer = truth_renderer(dataset, registry)
    measure = getattr(renderer, "coverage", None)
    if not callable(measure):
        raise InputError(
            f"{dataset.path}: the ground truth of instrument plugin {_plugin_name(dataset)!r} "
            "has no beam coverage"
        )
    origins, directions = _rays(dataset)
    rows, cols = origins.shape[:2]
    out = np.zeros((rows, cols))
    for r in range(rows):
        out[r] = np.asarray(measure(origins[r], directions[r]), dtype=np.float64).reshape(cols)
        if progress is not None:
            progress(r + 1, rows)
    return out
