"""The background and delta-path choices of a relit image, applied block by block from ``spots/``.

``relight_dataset`` sums every reflectance function against the environment as the fisheye sees it;
``SpotLighting.correct`` then changes, per block of scan points, what ``spots/`` (``field_spots``) found:

- ``background``: ``"blurred"`` keeps the transmitted spot as the dot product relit it (the paper's
  renderings, the background seen through the fisheye's pixels); ``"sharp"`` replaces it by ``(1 - alpha)``
  times the environment looked up at full resolution along the laser ray, at infinity (``background_at
  ="infinity"``: the ray's direction, what a compositor's background plate is) or on the wall
  (``"wall"``: the direction of the point where the ray meets the wall, as the stage measures its
  lighting); ``"none"`` removes it, leaving the object over black: with ``alpha`` as the matte, the
  premultiplied image a compositor puts over its own background.
- ``delta``: ``"sharp"`` relights each compact spot (mirror and glass paths) with the environment at full
  resolution in its direction, filtered to its own spread (``processing.spot_relight``), and a mirror
  point whose reflected beam went where the stage does not see (a port, the wall the object hides) as
  its neighbours predict (``processing.unseen_spots``): their reflectance times the environment in the
  direction their spots continue to; ``"seen"`` does the first only (such points stay as dark as
  measured); ``"blurred"`` keeps the dot product's.

Where ``alpha`` is unknown (NaN: the transmitted spot's place is not measured) nothing of the background
is changed and the pixel counts as covered. Where it is 0 (the whole beam passed; ``beam_matte.SNAP``) the
pixel is the background alone (``sharp``) or nothing (``none``): the rest of its dot product is noise.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np
import zarr
from numpy.typing import NDArray

from dualstage.processing import fisheye
from dualstage.processing.beam_matte import wall_exit
from dualstage.processing.errors import InputError
from dualstage.processing.fisheye import FisheyeCalibration
from dualstage.processing.spot_relight import footprint_radiance, texel_index, window_light, window_texels
from dualstage.processing.unseen_spots import UnseenLight, unseen_spots

from .dataset import Dataset
from .dataset_verify import reading, refuse_damaged
from .environment import EnvironmentMap
from .field_meta import field_fingerprint, measured_image_mask
from .spot_choices import BACKGROUND_AT, BACKGROUNDS, DELTAS, Background, BackgroundAt, Delta

FloatArray = NDArray[np.float64]

SPOT_ARRAYS = ("alpha", "transmitted_background", "expected", "count", "centre", "position", "energy")


def spots_state(dataset: Dataset) -> str:
    """``"current"`` (``spots/`` made from this field), ``"stale"`` (from an earlier one) or ``"none"``."""
    root = zarr.open_group(os.fspath(dataset.path), mode="r")
    group = root.get("spots")
    if not isinstance(group, zarr.Group) or "alpha" not in group:
        return "none"
    made_from = group.attrs.get("field_fingerprint")
    return "current" if made_from == field_fingerprint(dataset) else "stale"


def dataset_alpha(dataset: Dataset) -> NDArray[np.float32]:
    """The matte ``(R, C)`` of a dataset, 0..1, unknown points as covered (1); InputError without one."""
    _require(dataset, "the matte")
    refuse_damaged(dataset.path, ("spots/alpha",), quick=True)
    with reading(dataset.path, ("spots/alpha",)):
        alpha = np.asarray(zarr.open_array(os.fspath(dataset.path), path="spots/alpha", mode="r")[:])
    return np.where(np.isfinite(alpha), alpha, 1.0).astype(np.float32)


def _require(dataset: Dataset, what: str) -> None:
    state = spots_state(dataset)
    if state != "current":
        reason = "has no spots/ group" if state == "none" else "has a spots/ group from an earlier field"
        raise InputError(
            f"{dataset.path}: {what} needs the scan's matte and spots, and the dataset {reason}: "
            f"run `dualstage process {dataset.path}` again"
        )


@dataclass
class SpotLighting:
    """``spots/`` of one dataset, loaded for relighting under given choices."""

    calib: FisheyeCalibration
    background: Background
    background_at: BackgroundAt
    delta: Delta
    window_px: float
    matte_window_px: float
    index: NDArray[np.intp]
    arrays: dict[str, NDArray[Any]]
    origins: FloatArray
    directions: FloatArray
    unseen: UnseenLight | None

    @classmethod
    def load(
        cls,
        dataset: Dataset,
        calib: FisheyeCalibration,
        *,
        background: Background,
        background_at: BackgroundAt,
        delta: Delta,
    ) -> SpotLighting | None:
        """The corrections to make, or None where there are none (blurred background and delta paths)."""
        if background not in BACKGROUNDS:
            raise InputError(f"background: expected one of {', '.join(BACKGROUNDS)}, got {background!r}")
        if background_at not in BACKGROUND_AT:
            raise InputError(
                f"background_at: expected one of {', '.join(BACKGROUND_AT)}, got {background_at!r}"
            )
        if delta not in DELTAS:
            raise InputError(f"delta: expected one of {', '.join(DELTAS)}, got {delta!r}")
        if background == "blurred" and delta == "blurred":
            return None
        _require(dataset, f"background {background!r} and delta {delta!r}")
        store = os.fspath(dataset.path)
        read = ("rays/", "spots/", "field/texels")
        refuse_damaged(dataset.path, read, quick=True)  # a deleted chunk would read as zeros
        with reading(dataset.path, read):  # a changed byte: named when its chunk is read
            arrays: dict[str, NDArray[Any]] = {
                name: np.asarray(zarr.open_array(store, path=f"spots/{name}", mode="r")[...])
                for name in (*SPOT_ARRAYS, "background", "spread", "field_energy")
            }
            texels = np.asarray(zarr.open_array(store, path="field/texels", mode="r")[:])
            origins, directions = (np.asarray(a, dtype=np.float64) for a in dataset.rays())
        measured = measured_image_mask(dataset)
        index = texel_index(calib.height, calib.width, texels, measured[texels[:, 0], texels[:, 1]])
        rules = zarr.open_group(store, path="spots", mode="r").attrs.get("rules")
        if not isinstance(rules, dict) or not isinstance(rules.get("window_px"), int | float):
            raise InputError(f"{dataset.path}: spots: the rules it was measured with are missing")
        window = float(rules["window_px"])
        matte_window = float(rules.get("matte_window_px", window))
        unseen = _unseen(calib, arrays, measured, window) if delta == "sharp" else None
        return cls(
            calib,
            background,
            background_at,
            delta,
            window,
            matte_window,
            index,
            arrays,
            origins,
            directions,
            unseen,
        )

    def correct(
        self,
        relit: FloatArray,
        block: NDArray[np.floating],
        lighting: FloatArray,
        environments: list[EnvironmentMap],
        where: tuple[slice, slice],
    ) -> None:
        """Apply the choices to ``relit`` ``(E, P, 3)`` in place: the block ``(P, N, 3)`` of scan points
        ``where`` (rows, cols), relit under ``lighting`` ``(E, N, 3)`` of ``environments``."""
        pick = {name: values[where] for name, values in self.arrays.items()}
        points = block.shape[0]
        if self.delta != "blurred":
            count = pick["count"].reshape(points)
            spots = pick["centre"].shape[2]
            used = np.arange(spots)[None, :] < count[:, None]  # (P, S)
            if used.any():
                centres = pick["centre"].reshape(points, spots, 2)
                windows = np.where(used[..., None], window_texels(self.index, centres, self.window_px), -1)
                light = window_light(block, lighting, windows, pick["background"].reshape(points, spots, 3))
                position = pick["position"].reshape(points, spots, 2)[used].astype(np.float64)
                spread = pick["spread"].reshape(points, spots, 3)[used].astype(np.float64)
                energy = pick["energy"].reshape(points, spots, 3)[used].astype(np.float64)
                for e, env in enumerate(environments):
                    sharp = np.zeros((points, spots, 3))
                    sharp[used] = energy * footprint_radiance(env.radiance, self.calib, position, spread)
                    relit[e] += (sharp - light[e]).sum(axis=1)
        if self.unseen is not None:
            filled = self.unseen.filled[where].reshape(points)
            if filled.any():
                # The point is a mirror's: its reflectance (what it saw plus what it lost) times the
                # environment where its light went, instead of a dot product that holds only a part of
                # it and, in that part, the stage's own inter-reflections (the wall the beam lit).
                total = self.unseen.reflectance[where].reshape(points, 3)[filled]
                towards = self.unseen.direction[where].reshape(points, 3)[filled]
                for e, env in enumerate(environments):
                    relit[e, filled] = total * env.radiance(towards)
        if self.background == "blurred":
            return
        alpha = pick["alpha"].reshape(points).astype(np.float64)
        # Where the object takes the whole beam (alpha 1) or alpha is unknown, there is no transmitted spot
        # to replace: what the window holds is the object's own light, and it stays.
        known = np.isfinite(alpha)
        passed = known & (alpha < 1.0)
        centres = np.floor(pick["expected"].reshape(points, 1, 2)).astype(np.intp)
        windows = np.where(
            passed[:, None, None], window_texels(self.index, centres, self.matte_window_px), -1
        )
        light = window_light(block, lighting, windows, pick["transmitted_background"].reshape(points, 1, 3))
        relit -= light[:, :, 0]
        # Where the whole beam passed (alpha 0), no object is there: what the dot product holds beyond the
        # transmitted spot is the field's noise against the environment (1.4 % rms of the background under
        # the sun-and-sky map on the virtual stage), not light, and the pixel is the background alone.
        relit[:, alpha == 0.0] = 0.0
        if self.background == "none":
            return
        o = self.origins[where].reshape(points, 3)
        d = self.directions[where].reshape(points, 3)
        if self.background_at == "infinity":
            towards = d / np.linalg.norm(d, axis=1, keepdims=True)
        else:
            towards = wall_exit(o, d)
        share = np.where(known, 1.0 - np.clip(alpha, 0.0, 1.0), 0.0)[:, None]
        for e, env in enumerate(environments):
            relit[e] += share * env.radiance(towards)


def _unseen(
    calib: FisheyeCalibration, arrays: dict[str, NDArray[Any]], measured: NDArray[np.bool_], window_px: float
) -> UnseenLight:
    """``unseen_spots`` over the whole scan: a direction is hidden where a spot's window about its pixel
    reaches a pixel the field did not measure (or leaves the image)."""

    def hidden(directions: FloatArray) -> NDArray[np.bool_]:
        rows, cols = fisheye.direction_to_pixel(calib, directions)
        ok = np.isfinite(rows) & np.isfinite(cols)
        centres = np.stack([np.where(ok, rows, 0.0), np.where(ok, cols, 0.0)], axis=-1)
        windows = window_texels(seen_index, np.floor(centres).astype(np.intp), window_px)
        return np.asarray(~ok | (windows < 0).any(axis=-1))

    seen_index = np.where(measured, 0, -1).astype(np.intp)
    position = arrays["position"].astype(np.float64)
    used = np.arange(position.shape[2])[None, None, :] < arrays["count"][..., None]
    towards = np.zeros((*position.shape[:3], 3))
    towards[used] = fisheye.pixel_to_direction(calib, position[used][:, 0], position[used][:, 1])
    seen = arrays["field_energy"].astype(np.float64)
    energy = arrays["energy"].astype(np.float64)
    return unseen_spots(
        arrays["alpha"], seen, arrays["count"], directions=towards, energy=energy, hidden=hidden
    )
