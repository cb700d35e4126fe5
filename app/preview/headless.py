"""One preview frame without a window: ``dualstage render --method preview`` and exports.

The dataset's preview cache (``dualstage process`` writes it) through the GPU renderer in a standalone EGL
context, returned as ``relight_dataset`` returns the exact relight, so the command line writes both alike.

``background``: ``"blurred"`` is the preview as it relights (the transmitted beam through the fisheye's
pixels); ``"sharp"`` puts the environment at full resolution along the ray where the whole beam passed the
object (matte 0), as the relighting window's preview does; ``"none"`` leaves those pixels black. A partly
covered edge pixel keeps the preview's blurred share of the background, and mirror and glass spots are the
preview's (blurred): the exact relight (``--method exact``) replaces both.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dualstage.instrument.dataset import Dataset
from dualstage.instrument.dataset_verify import reading, refuse_damaged
from dualstage.instrument.environment import EnvironmentMap
from dualstage.instrument.preview_cache import load_preview
from dualstage.instrument.spot_choices import BACKGROUNDS, Background
from dualstage.instrument.spot_lighting import dataset_alpha
from dualstage.processing.errors import InputError

from .gl_context import release_standalone, standalone_context
from .gl_preview import GlPreviewRenderer


def render_preview(
    path: str | os.PathLike[str],
    environment: str | os.PathLike[str] | EnvironmentMap,
    *,
    rotation: ArrayLike | None = None,
    exposure_ev: float = 0.0,
    progress: Callable[[int, int], None] | None = None,
    background: Background = "blurred",
) -> NDArray[np.float64]:
    """The dataset relit by the GPU preview, ``(R, C, 3)``: row 0 at the top, in the environment's
    radiance units times ``2 ** exposure_ev``.

    ``InputError`` if the dataset has no preview cache (the message says to run ``dualstage process``);
    ``gl_context.GlUnavailableError`` without OpenGL 4.3 through EGL. ``background``: see the module
    docstring (anything but ``"blurred"`` needs the matte ``process`` writes).
    """
    if background not in BACKGROUNDS:
        raise InputError(f"background: expected one of {', '.join(BACKGROUNDS)}, got {background!r}")
    if isinstance(environment, EnvironmentMap):
        if rotation is not None:
            raise InputError("rotation: give it to the EnvironmentMap, or give a file or builtin:NAME")
        env = environment
    else:
        env = EnvironmentMap.load(environment, rotation=rotation)
    transport, texels, solid_angle, calibration = load_preview(path)
    ctx = standalone_context()
    try:
        renderer = GlPreviewRenderer(ctx, transport, texels, solid_angle, calibration)
        renderer.set_environment(env)
        image = renderer.render(exposure_ev=exposure_ev)
        renderer.release()
    finally:
        release_standalone(ctx)
    out = image.astype(np.float64)
    if background != "blurred":
        _replace_background(Path(path), out, env, background, exposure_ev)
    if progress is not None:
        progress(1, 1)
    return out


def _replace_background(
    path: Path, image: NDArray[np.float64], env: EnvironmentMap, background: Background, exposure_ev: float
) -> None:
    """Where the whole beam passed the object: the environment along the ray, or black (in place)."""
    dataset = Dataset.open(path)
    passed = dataset_alpha(dataset) == 0.0  # InputError, naming process, without a current matte
    if background == "none":
        image[passed] = 0.0
        return
    refuse_damaged(dataset.path, ("rays/",), quick=True)
    with reading(dataset.path, ("rays/",)):
        directions = np.asarray(dataset.rays()[1], dtype=np.float64)[passed]
    unit = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    image[passed] = env.radiance(unit) * 2.0**exposure_ev
