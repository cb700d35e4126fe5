"""The relighting window's automatic exposure before any exact relight exists: from the dataset's preview
data (its compressed transport relit on the CPU, ``preview_transport.relight_transport``), so the window
opens, and a new map shows, exposed as the *Auto* button would expose it (``tonemap.auto_exposure_ev``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dualstage.instrument.environment import EnvironmentMap
from dualstage.processing.preview_transport import relight_transport
from dualstage.processing.tonemap import auto_exposure_ev

from .preview_data import PreviewData


def preview_relight(
    data: PreviewData, environment: EnvironmentMap, rotation: ArrayLike
) -> NDArray[np.float64]:
    """The preview's relit image (R, C, 3), linear, exposure 0, of ``environment`` turned by ``rotation``."""
    posed = environment.rotated(np.asarray(rotation, dtype=np.float64))
    radiance = posed.fisheye_radiance(data.fisheye)[data.texels[:, 0], data.texels[:, 1]]
    return relight_transport(data.transport, radiance * data.solid_angle[:, None], data.texels)


def preview_exposure_ev(
    data: PreviewData, environment: EnvironmentMap, rotation: ArrayLike, *, background: bool
) -> float:
    """The automatic EV of the preview's image of that pose; only the object's pixels count without the
    ``background`` (as the window's *Auto* does)."""
    image = preview_relight(data, environment, rotation)
    if not background:
        image = image * data.foreground[..., None]
    return auto_exposure_ev(image)
