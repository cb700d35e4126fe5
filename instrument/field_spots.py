"""``spots/``: each scan point's matte and compact spots, measured from its processed reflectance function.

Run by ``process`` after the field (a ``PREVIEW_WRITERS`` entry, before the preview cache). For each scan
point it reads the reflectance function, finds the window at the expected place of the directly
transmitted beam (``processing.beam_matte``: its ray from ``rays/`` meets the wall there) and the compact
spots elsewhere (``processing.compact_spots``: mirror reflections, refracted spots), and stores

=========================  ====================  ============================================================
array                      shape, dtype          meaning
=========================  ====================  ============================================================
``alpha``                  (R, C) float32        beam coverage 0..1; NaN: the expected place unmeasured
``transmitted``            (R, C, 3) float32     energy found at the expected place (fraction of the beam)
``transmitted_background`` (R, C, 3) float32     its ring's median reflectance, 1/sr
``expected``               (R, C, 2) float32     expected pixel (row, col), continuous (centres at +0.5)
``count``                  (R, C) uint8          compact spots found, 0..S
``centre``                 (R, C, S, 2) int32    each spot's window centre pixel (row, col)
``position``               (R, C, S, 2) float32  each spot's centroid (row, col), continuous
``energy``                 (R, C, S, 3) float32  each spot's energy per channel (fraction of the beam)
``background``             (R, C, S, 3) float32  each spot's ring median, 1/sr
``spread``                 (R, C, S, 3) float32  its own covariance (rr, rc, cc) px^2, lens taken out
``field_energy``           (R, C, 3) float32     the field's ``sum F dOmega`` per channel (its reflectance)
=========================  ====================  ============================================================

The attributes hold the rules (``SpotRules``), the lens's point-spread rms measured from the transmitted
spots of uncovered scan points (the scan measures its own lens), the field fingerprint it was made from
(``preview_cache.field_fingerprint``: a field processed again makes it stale) and a summary for ``info``.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

import numpy as np
import zarr
from numpy.typing import NDArray

from dualstage.processing import fisheye
from dualstage.processing.beam_matte import alpha_of, expected_pixel, transmitted_spot
from dualstage.processing.compact_spots import SpotImage, SpotRules, find_compact_spots

from .dataset import Dataset
from .dataset_arrays import WRITE_ALL, checksummed
from .dataset_verify import reading, refuse_damaged
from .field_kernel import field_array
from .field_meta import field_fingerprint, measured_image_mask
from .relight_dataset import field_fisheye

#: Scan points below this coverage are background: their transmitted spot measures the lens's blur.
BACKGROUND_ALPHA = 0.02
#: Used where no scan point is background (the object fills the scan): the virtual stage's lens, pixels.
DEFAULT_PSF_PX = 0.5


def spot_arrays(rows: int, cols: int, spots: int) -> dict[str, tuple[tuple[int, ...], str]]:
    """Shape and dtype of each array of ``spots/`` (see the module docstring)."""
    return {
        "alpha": ((rows, cols), "float32"),
        "transmitted": ((rows, cols, 3), "float32"),
        "transmitted_background": ((rows, cols, 3), "float32"),
        "expected": ((rows, cols, 2), "float32"),
        "count": ((rows, cols), "uint8"),
        "centre": ((rows, cols, spots, 2), "int32"),
        "position": ((rows, cols, spots, 2), "float32"),
        "energy": ((rows, cols, spots, 3), "float32"),
        "background": ((rows, cols, spots, 3), "float32"),
        "spread": ((rows, cols, spots, 3), "float32"),
        "field_energy": ((rows, cols, 3), "float32"),
    }


def write_spots(dataset: Dataset, *, rules: SpotRules | None = None) -> None:
    """Measure every scan point of ``dataset``'s field into its ``spots/`` group (replacing any)."""
    rules = rules or SpotRules()
    store = os.fspath(dataset.path)
    calib = field_fisheye(dataset)
    field = field_array(store, "reflectance")
    texels = np.asarray(field_array(store, "texels")[:])
    texel_omega = np.asarray(field_array(store, "solid_angle")[:], dtype=np.float32)  # as relighting sums
    omega = fisheye.solid_angle_map(calib)
    measured = measured_image_mask(dataset)
    refuse_damaged(dataset.path, ("rays/",), quick=True)
    with reading(dataset.path, ("rays/",)):
        origins, directions = (np.asarray(a, dtype=np.float64) for a in dataset.rays())
    expected = expected_pixel(calib, origins, directions)
    rows, cols = int(field.shape[0]), int(field.shape[1])
    s = rules.max_spots
    out: dict[str, NDArray[Any]] = {
        name: np.zeros(shape, dtype=dtype) for name, (shape, dtype) in spot_arrays(rows, cols, s).items()
    }
    out["expected"][:] = expected
    rms_px = np.full((rows, cols), np.nan)
    br, bc = (int(v) for v in field.chunks[:2])
    image = np.zeros((*omega.shape, 3), dtype=np.float32)
    for r0 in range(0, rows, br):
        for c0 in range(0, cols, bc):
            block = np.asarray(field[r0 : r0 + br, c0 : c0 + bc], dtype=np.float32)
            h, w = block.shape[:2]
            out["field_energy"][r0 : r0 + h, c0 : c0 + w] = np.einsum("rcnk,n->rck", block, texel_omega)
            for i in range(block.shape[0]):
                for j in range(block.shape[1]):
                    r, c = r0 + i, c0 + j
                    image[texels[:, 0], texels[:, 1]] = block[i, j]
                    view = SpotImage(image, omega, measured)
                    centre, m = transmitted_spot(view, expected[r, c], rules)
                    out["alpha"][r, c] = alpha_of(m)
                    out["transmitted"][r, c] = m.energy
                    out["transmitted_background"][r, c] = m.background
                    rms_px[r, c] = m.rms_px
                    found = find_compact_spots(view, rules, exclude=centre)
                    out["count"][r, c] = len(found)
                    for k, spot in enumerate(found):
                        out["centre"][r, c, k] = spot.centre
                        out["position"][r, c, k] = spot.measure.position
                        out["energy"][r, c, k] = spot.measure.energy
                        out["background"][r, c, k] = spot.measure.background
                        cov = spot.measure.covariance
                        out["spread"][r, c, k] = (cov[0, 0], cov[0, 1], cov[1, 1])
    psf = _lens_rms(out["alpha"], rms_px)
    out["spread"][:] = own_spread(out["spread"], psf)
    _store(dataset, out, rules, psf, field.chunks[:2])


def own_spread(measured: NDArray[np.float32], lens_rms_px: float) -> NDArray[np.float32]:
    """Covariances ``(..., 3)`` (rr, rc, cc; px^2) with the lens's (``lens_rms_px`` per axis, the pixel's
    box included: it is measured on transmitted spots as these are) taken out: a spot's own shape, the
    beam's footprint after the mirror or glass. Made positive semi-definite (noise can push a spot
    narrower than the lens)."""
    m = np.asarray(measured, dtype=np.float64)
    cov = np.stack([np.stack([m[..., 0], m[..., 1]], -1), np.stack([m[..., 1], m[..., 2]], -1)], -2)
    cov = cov - lens_rms_px**2 * np.eye(2)
    values, vectors = np.linalg.eigh(cov)
    values = np.clip(values, 0.0, None)
    fixed = np.einsum("...ik,...k,...jk->...ij", vectors, values, vectors)
    return np.stack([fixed[..., 0, 0], fixed[..., 0, 1], fixed[..., 1, 1]], axis=-1).astype(np.float32)


def _lens_rms(alpha: NDArray[np.float32], rms_px: NDArray[np.float64]) -> float:
    """Median rms radius (pixels, per axis) of the transmitted spots of uncovered scan points."""
    background = (alpha < BACKGROUND_ALPHA) & np.isfinite(rms_px)
    return float(np.median(rms_px[background])) if background.any() else DEFAULT_PSF_PX


def _store(
    dataset: Dataset, out: dict[str, NDArray[Any]], rules: SpotRules, psf: float, block: tuple[int, ...]
) -> None:
    root = zarr.open_group(os.fspath(dataset.path), mode="r+")
    if "spots" in root:
        del root["spots"]
    group = root.create_group("spots")
    for name, values in out.items():
        chunks = (*block, *values.shape[2:])
        array = group.create_array(
            name, shape=values.shape, chunks=chunks, dtype=values.dtype, compressors=checksummed()
        ).with_config(WRITE_ALL)
        array[...] = values
    alpha = out["alpha"]
    known = np.isfinite(alpha)
    group.attrs.update(
        {
            "rules": dataclasses.asdict(rules),
            "lens_rms_px": psf,
            "field_fingerprint": field_fingerprint(dataset),
            "summary": {
                "scan_points": int(alpha.size),
                "covered": int(np.count_nonzero(alpha[known] >= 0.5)),
                "partly_covered": int(np.count_nonzero((alpha[known] > 0.05) & (alpha[known] < 0.95))),
                "unknown": int(np.count_nonzero(~known)),
                "mean_alpha": float(alpha[known].mean()) if known.any() else None,
                "with_spots": int(np.count_nonzero(out["count"])),
                "spots": int(out["count"].sum()),
            },
        }
    )
