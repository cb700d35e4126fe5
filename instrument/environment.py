"""An environment map under a rotation, as the two look-ups relighting and ground truth need.

- ``radiance(directions)``: point radiance arriving from world directions, bilinear on a lat-long map
  (the map itself when it is an unrotated lat-long, else the map resampled into one with the rotation):
  what a mirror or glass path sees where it leaves the scene.
- ``fisheye_radiance(calib)``: the mean radiance over the directions each fisheye texel sees, resampled
  with energy kept (``processing.envmap.envmap_to_fisheye``): what a reflectance function is summed
  against, and the right quadrature for diffuse and glossy light even under a sun smaller than a texel.

Rotations follow docs/conventions.md: ``L'(d) = L(R^-1 d)``.

The fisheye resampling (1-2 s for a 512-row map into a 384 px fisheye) is remembered for the last few
(map, rotation, fisheye) triples across ``EnvironmentMap`` objects, so that relighting the same pose again
(the relighting window's still export at rest, a render after a preview) does not resample again. A map's
image is read-only, so the object's identity names its contents.
"""

from __future__ import annotations

import os
import threading
import weakref
from collections import OrderedDict
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dualstage.processing import envmap
from dualstage.processing.envmap import filtering, layouts
from dualstage.processing.errors import InputError
from dualstage.processing.fisheye import FisheyeCalibration
from dualstage.processing.rotation import check_rotation

FloatArray = NDArray[np.float64]

#: How many fisheye resamplings are remembered (each is H x W x 3 float64: 3.5 MB at 384 px).
FISHEYE_CACHE_SIZE = 8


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
        array = np.asarray(image, dtype=np.float64)
        # A copy the caller cannot change under the cache (rotated() shares it); a read-only view may still
        # see a writeable base change, so only a read-only array owning its data is kept as it is.
        if array.flags.writeable or not array.flags.owndata:
            array = array.copy()
            array.flags.writeable = False
        self.image = array
        self.layout = layouts.check_layout(layout)
        layouts.layout_size(self.layout, self.image.shape)
        self.rotation = np.eye(3) if rotation is None else check_rotation(rotation)
        self._latlong: FloatArray | None = None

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
        """Read-only ``(H, W, 3)``; see the module for the cache."""
        return _FISHEYE_CACHE.get(self, calib)


class _FisheyeCache:
    """The last :data:`FISHEYE_CACHE_SIZE` fisheye resamplings, keyed by map image (its identity, held
    weakly), layout, rotation and calibration; safe from several threads (the GUI relights off its own)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._lock = threading.Lock()
        self._entries: OrderedDict[tuple[object, ...], tuple[weakref.ref[FloatArray], FloatArray]] = (
            OrderedDict()
        )

    def get(self, env: EnvironmentMap, calib: FisheyeCalibration) -> FloatArray:
        key = (id(env.image), env.layout, env.rotation.tobytes(), calib)
        with self._lock:
            entry = self._entries.get(key)
            if entry is not None and entry[0]() is env.image:  # not another image at a reused address
                self._entries.move_to_end(key)
                return entry[1]
        result = envmap.envmap_to_fisheye(env.image, env.layout, calib, rotation=env.rotation)
        result.flags.writeable = False
        with self._lock:
            for dead in [k for k, (image, _) in self._entries.items() if image() is None]:
                del self._entries[dead]  # a map no longer in use: free its resamplings now
            self._entries[key] = (weakref.ref(env.image), result)
            self._entries.move_to_end(key)
            while len(self._entries) > self.size:
                self._entries.popitem(last=False)
        return result


_FISHEYE_CACHE = _FisheyeCache(FISHEYE_CACHE_SIZE)
