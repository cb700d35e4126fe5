"""An environment map under a rotation, as the two look-ups relighting and ground truth need.

- ``radiance(directions)``: point radiance arriving from world directions, bilinear on a lat-long map
  (the map itself when it is an unrotated lat-long, else the map resampled into one with the rotation):
  what a mirror or glass path sees where it leaves the scene.
- ``fisheye_radiance(calib)``: the mean radiance over the directions each fisheye texel sees, resampled
  with energy kept (``processing.envmap.envmap_to_fisheye``): what a reflectance function is summed
  against, and the right quadrature for diffuse and glossy light even under a sun smaller than a texel.

Rotations follow docs/conventions.md: ``L'(d) = L(R^-1 d)``.
"""

from __future__ import annotations

import os
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dualstage.processing import envmap
from dualstage.processing.envmap import filtering, layouts
from dualstage.processing.errors import InputError
from dualstage.processing.fisheye import FisheyeCalibration
from dualstage.processing.rotation import check_rotation

FloatArray = NDArray[np.float64]


class Environment(Protocol):
    """What a ground-truth renderer receives (``PluginSpec.extras["truth"]``, docs/plugins.md)."""

    def radiance(self, directions: FloatArray) -> FloatArray:
        """Radiance ``(M, 3)`` arriving from unit world directions ``(M, 3)``."""
        ...

    def fisheye_radiance(self, calib: FisheyeCalibration) -> FloatArray:
        """Mean radiance ``(H, W, 3)`` over each texel of fisheye ``calib``; 0 outside its circle."""
        ...


class EnvironmentMap:
    """An environment map (``(H, W, 3)`` linear radiance in ``layout``) turned by ``rotation``."""

    def __init__(self, image: ArrayLike, layout: str, *, rotation: ArrayLike | None = None) -> None:
        self.image = np.asarray(image, dtype=np.float64)
        self.layout = layouts.check_layout(layout)
        layouts.layout_size(self.layout, self.image.shape)
        self.rotation = np.eye(3) if rotation is None else check_rotation(rotation)
        self._latlong: FloatArray | None = None
        self._fisheye: dict[FisheyeCalibration, FloatArray] = {}

    @classmethod
    def load(
        cls,
        spec: str | os.PathLike[str],
        *,
        rotation: ArrayLike | None = None,
        size: int | None = None,
        layout: str | None = None,
    ) -> EnvironmentMap:
        """From a file or ``builtin:NAME[?key=value&...]`` (``size``: a built-in map's lat-long height)."""
        loaded = envmap.load_envmap(os.fspath(spec), size=size, layout=layout)
        return cls(loaded.image, loaded.layout, rotation=rotation)

    def rotated(self, rotation: ArrayLike) -> EnvironmentMap:
        """The same map turned further by ``rotation`` (3, 3): a light at ``d`` ends up at ``rotation @
        self.rotation @ d``."""
        return EnvironmentMap(self.image, self.layout, rotation=check_rotation(rotation) @ self.rotation)

    def latlong(self) -> FloatArray:
        """The rotated environment as a lat-long map, float64 ``(h, 2h, 3)`` (resampled once)."""
        if self._latlong is None:
            if self.layout == layouts.LATLONG and np.array_equal(self.rotation, np.eye(3)):
                self._latlong = self.image
            else:
                size = envmap.matching_size(self.layout, self.image.shape, layouts.LATLONG)
                self._latlong = envmap.resample(
                    self.image, self.layout, layouts.LATLONG, size=size, rotation=self.rotation
                )
        return self._latlong

    def radiance(self, directions: FloatArray) -> FloatArray:
        d = np.asarray(directions, dtype=np.float64)
        if d.ndim != 2 or d.shape[1] != 3:
            raise InputError(f"directions: expected shape (M, 3), got {d.shape}")
        image = self.latlong()
        shape = (int(image.shape[0]), int(image.shape[1]))
        rows, cols = layouts.direction_to_pixel(layouts.LATLONG, shape, d)
        index, weight = filtering.bilinear_taps(shape, rows, cols, wrap_columns=True)
        flat = image.reshape(-1, 3)
        return np.asarray(np.einsum("mk,mkc->mc", weight, flat[index]))

    def fisheye_radiance(self, calib: FisheyeCalibration) -> FloatArray:
        if calib not in self._fisheye:
            self._fisheye[calib] = envmap.envmap_to_fisheye(
                self.image, self.layout, calib, rotation=self.rotation
            )
        return self._fisheye[calib]
