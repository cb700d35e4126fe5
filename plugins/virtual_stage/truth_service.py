"""The plugin's ``truth`` extra: the ground truth of a dataset the virtual stage recorded.

``truth(description)`` rebuilds the stage from the configuration the dataset's instrument description holds
(``description["virtual_stage"]``, written by ``build_virtual_stage``) and renders the scene along any rays
with the environment on the sphere wall, as the stage measures it (``StageTruth.render(at="wall")``).
Diffuse and glossy light is integrated over the environment's mean radiance per quadrature texel
(energy kept under small bright lights). Where mirror and glass paths, and rays that miss the object,
leave the scene, the environment is looked up as the stage resolves it: its mean radiance over the texel
of the stage's own fisheye there (bilinear between texel centres). A stage records lighting no finer than
its fisheye's texels, so a sun smaller than a texel is a texel-sized light in any relit scan; the truth
puts it there too, instead of hitting or missing a 0.5-degree disc with a thin ray.

``render(..., resolution="full")`` is the truth without the camera's resolution, the target of relighting
that resolves more than the fisheye does (a sharp background, sharp mirror and glass paths): wherever light
leaves the scene (rays that miss the object, mirror and glass paths) the environment is looked up at the
map's own resolution (``Environment.radiance``, bilinear on its lat-long), on the wall or at infinity, and
averaged over the true laser beam wherever a mirror or glass spreads it or the beam is only partly covered
(``StageTruth.render(footprint=True)``): the beam's footprint and divergence, no camera blur. Diffuse and
glossy light is the same quadrature in both. ``coverage`` is the true share of each beam that meets an
object: the alpha matte a relit scan should recover.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import ValidationError
from scipy import ndimage

from dualstage.instrument.environment import Environment
from dualstage.processing import fisheye

from .config import StageConfig
from .truth import StageTruth

FloatArray = NDArray[np.float64]
#: ``"stage"``: escapes seen as the stage's fisheye resolves them; ``"full"``: at the map's own resolution.
Resolution = Literal["stage", "full"]
RESOLUTIONS: tuple[Resolution, ...] = ("stage", "full")


class DatasetTruth:
    """Renders what the stage described by ``config`` would see along given rays."""

    def __init__(self, config: StageConfig, *, grid: int = 384) -> None:
        self.truth = StageTruth(config)
        self.grid = grid
        self.calib = self.truth.calibration

    def reflectance_function(self, x: float, y: float) -> NDArray[np.float32]:
        """The exact reflectance function of galvo command (x, y), (H, W, 3) 1/sr over the stage's
        fisheye, as a noiseless scan would record it (``StageTruth.reflectance_function``)."""
        return self.truth.reflectance_function(x, y)

    def coverage(self, origins: ArrayLike, directions: ArrayLike) -> FloatArray:
        """The true beam coverage (P,) of rays (P, 3), 0..1 (``StageTruth.coverage``)."""
        return self.truth.coverage(origins, directions)

    def render(
        self,
        origins: ArrayLike,
        directions: ArrayLike,
        environment: Environment,
        *,
        resolution: Resolution = "stage",
        at: Literal["wall", "infinity"] = "wall",
        background: bool = True,
    ) -> FloatArray:
        """Radiance (P, 3) along rays (P, 3) in world coordinates, in the environment's units.

        ``resolution``: ``"stage"`` (the environment where light leaves the scene as the stage's fisheye
        resolves it) or ``"full"`` (at the map's own resolution, over the true beam's footprint); see the
        module. ``at``: the environment on the sphere wall (as the stage measures it) or at infinity.
        ``background=False``: the object alone over black, premultiplied by its coverage (the light of
        beam rays that meet no object left out).
        """
        if resolution not in RESOLUTIONS:
            raise ValueError(f"resolution: expected 'stage' or 'full', got {resolution!r}")
        if resolution == "full":
            return self.truth.render(
                origins,
                directions,
                environment.radiance,
                at=at,
                grid=self.grid,
                grid_environment=environment.fisheye_radiance,
                footprint=True,
                background=background,
            )
        texels = environment.fisheye_radiance(self.calib)

        def at_stage_resolution(d: FloatArray) -> FloatArray:
            rows, cols = fisheye.direction_to_pixel(self.calib, d)
            where = np.stack([rows - 0.5, cols - 0.5])
            return np.stack(
                [ndimage.map_coordinates(texels[..., c], where, order=1, mode="nearest") for c in range(3)],
                axis=-1,
            )

        # Each scan pixel is the stage's laser beam where a mirror or glass spreads it, as recorded.
        return self.truth.render(
            origins,
            directions,
            at_stage_resolution,
            at=at,
            grid=self.grid,
            grid_environment=environment.fisheye_radiance,
            beam=True,
            background=background,
        )


def truth(description: Mapping[str, Any]) -> DatasetTruth:
    """``extras["truth"]``: the renderer for a dataset whose instrument ``description`` this plugin wrote."""
    if description.get("kind") != "virtual stage" or "virtual_stage" not in description:
        raise ValueError("the dataset was not recorded by the virtual stage: it has no ground truth")
    try:
        config = StageConfig.model_validate(description["virtual_stage"])
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(part) for part in first["loc"])
        raise ValueError(f"the dataset's virtual_stage configuration: {where}: {first['msg']}") from None
    return DatasetTruth(config)
