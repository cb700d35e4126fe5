"""One preview frame without a window: ``dualstage render --method preview`` and exports.

The dataset's preview cache (``dualstage process`` writes it) through the GPU renderer in a standalone EGL
context, returned as ``relight_dataset`` returns the exact relight, so the command line writes both alike.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dualstage.instrument.environment import EnvironmentMap
from dualstage.instrument.preview_cache import load_preview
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
) -> NDArray[np.float64]:
    """The dataset relit by the GPU preview, ``(R, C, 3)``: row 0 at the top, in the environment's
    radiance units times ``2 ** exposure_ev``.

    ``InputError`` if the dataset has no preview cache (the message says to run ``dualstage process``);
    ``gl_context.GlUnavailableError`` without OpenGL 4.3 through EGL.
    """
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
    if progress is not None:
        progress(1, 1)
    return image.astype(np.float64)
