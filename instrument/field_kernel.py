"""The chain that turns the raw bracket of one scan pixel into its reflectance function, from processing/.

For each scan pixel, in the order of docs/radiometry.md:

1. the dark frame of each exposure replaces the uniform black level (``hdr.subtract_dark``), where the
   dataset has dark frames; otherwise the calibration's black level is used as it is;
2. HDR merge (``hdr.merge_linear``) with the calibration's noise model at the plan's gain: electrons per DN
   ``g_1 / gain``, read noise ``sigma_1 * gain`` DN, clip ``min(2^bits - 1, black + gain (clip_1 - black))``;
   an 8-bit camera's codes are merged through the calibration's ``camera.response`` instead
   (``response.merge_nonlinear_hdr``, code-128 units per second; black 0, so dark frames are not used);
3. division by the flat field (``Calibration.flat_field_map``);
4. ``L_avg`` over the whole sphere (``bounce_light.average_radiance``; ports are holes, the region the object
   hides, ``fisheye.object_mask``, is filled from its ring) and ``R = L - rho L_avg``;
5. division by ``k`` (``Calibration.reflectance_scale`` at the plan's gain and laser power): 1/sr.

Texels the stage cannot measure, ports and the wall the object hides, are set to 0 (their values would be
``-rho L_avg`` and the object's own appearance): a relit image gets no light from those directions.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import zarr
from numpy.typing import NDArray

from dualstage.processing import bounce_light, fisheye, hdr, response
from dualstage.processing.errors import InputError

from .calibration import Calibration, calibration_from_dict
from .dataset_arrays import WRITE_ALL
from .field_fast import FusedPixel
from .stage_clock import STAGES, StageClock

#: Per-scan-pixel summary columns a block task returns: the largest |R| (1/sr), the clipped texels,
#: and L_avg per channel (DN/s after the flat field).
SUMMARY = ("peak", "clipped_texels", "l_avg_r", "l_avg_g", "l_avg_b")


@dataclass(frozen=True)
class FieldRecipe:
    """What a worker needs to process blocks: small and picklable (the calibration as its file contents).

    Attributes
    ----------
    calibration : str
        The calibration file's contents as JSON (hashable, so a worker builds its maps once).
    gain : float
        Camera gain of the scan (``plan["gain"]``).
    power_w : float
        Laser power of the scan, W (``plan["laser_power_w"]``).
    """

    calibration: str
    gain: float
    power_w: float
    #: The fused chain (``field_fast``) where the camera is linear; False: the numpy reference chain
    #: (``dualstage bench process --kernel reference`` times it beside the fused one).
    fused: bool = True

    @classmethod
    def from_dataset(cls, calibration: dict[str, Any], plan: dict[str, Any]) -> FieldRecipe:
        gain = float(plan.get("gain", 1.0))
        if "laser_power_w" not in plan:
            raise InputError("plan: laser_power_w is missing; the reflectance scale needs the laser power")
        return cls(json.dumps(calibration, sort_keys=True), gain, float(plan["laser_power_w"]))


class FieldKernel:
    """The per-pixel chain for one calibration, gain and power (see the module docstring)."""

    def __init__(self, recipe: FieldRecipe) -> None:
        calib = calibration_from_dict(json.loads(recipe.calibration), source="dataset calibration")
        self.calibration: Calibration = calib
        fish = calib.fisheye_calibration()
        self.valid = fisheye.valid_mask(fish)
        self.solid_angle = fisheye.solid_angle_map(fish)
        ports = calib.ports()
        self.port = fisheye.port_mask(fish, ports) if ports else np.zeros(self.valid.shape, bool)
        self.hidden = fisheye.object_mask(fish, calib.sphere.object_radius)
        self.flat = calib.flat_field_map()
        self.albedo = np.asarray(calib.sphere.albedo, dtype=np.float64)
        self.scale = calib.reflectance_scale(gain=recipe.gain, power_w=recipe.power_w)
        #: (N,) texels in ``fisheye.valid_mask`` order that see only wall: no part in a port (a pixel on a
        #: port's edge records part of its black), not hidden by the object.
        self.measured = (fisheye.wall_mask(fish, ports) & ~self.hidden)[self.valid]
        cam = calib.camera
        #: (256, 3) for an 8-bit camera, whose codes are linear only through it; None for a linear one.
        self.response = calib.camera_response()
        g = recipe.gain
        self.black_level = float(cam.black_level_dn)
        self.saturation = float(
            min(2**cam.bit_depth - 1, cam.black_level_dn + g * (cam.saturation_dn - cam.black_level_dn))
        )
        self.electrons_per_dn = float(cam.electrons_per_dn / g)
        self.read_noise = float(cam.read_noise_dn * g)
        #: The fused chain (``field_fast``) for a linear camera; None: the reference path (8-bit codes).
        self.fused = FusedPixel(self) if self.response is None and recipe.fused else None

    @property
    def texels(self) -> int:
        return int(self.measured.size)

    def merge(
        self, frames: NDArray[Any], exposure_times: NDArray[np.float64], dark: NDArray[np.float32] | None
    ) -> hdr.HdrMerge:
        """HDR merge of one scan pixel's bracket ``(E, H, W, 3)`` raw DN (or 8-bit codes)."""
        if self.response is not None:
            return response.merge_nonlinear_hdr(frames, exposure_times, self.response)
        raw: NDArray[Any] = frames
        if dark is not None:
            raw = hdr.subtract_dark(frames, dark, black_level=self.black_level, saturation=self.saturation)
        return hdr.merge_linear(
            raw,
            exposure_times,
            black_level=self.black_level,
            saturation=self.saturation,
            gain=self.electrons_per_dn,
            read_noise=self.read_noise,
        )

    def pixel(
        self,
        frames: NDArray[Any],
        exposure_times: NDArray[np.float64],
        dark: NDArray[np.float32] | None,
        clock: StageClock | None = None,
    ) -> tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.float64]]:
        """One scan pixel: reflectance ``(N, 3)`` float32 1/sr, clipped ``(N,)``, ``L_avg`` ``(3,)`` DN/s;
        through the fused chain where there is one (``field_fast``), else ``reference_pixel``. Each
        stage's time goes on ``clock`` when given."""
        if self.fused is not None:
            return self.fused.pixel(frames, exposure_times, dark, clock)
        return self.reference_pixel(frames, exposure_times, dark, clock)

    def reference_pixel(
        self,
        frames: NDArray[Any],
        exposure_times: NDArray[np.float64],
        dark: NDArray[np.float32] | None,
        clock: StageClock | None = None,
    ) -> tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.float64]]:
        """The chain of the module docstring in numpy, step by step: what the fused one is tested against."""
        merged = self.merge(frames, exposure_times, dark)
        if clock is not None:
            clock.lap("merge")
        radiance = merged.radiance / self.flat[..., None]
        l_avg = bounce_light.average_radiance(
            radiance, self.solid_angle, port_mask=self.port, fill_mask=self.hidden
        )
        # A frame with no light is noise around zero and its mean may come out just below it; its floor is
        # then zero, not negative (the difference is at the noise level of L_avg itself).
        floor = np.maximum(l_avg, 0.0)
        corrected = bounce_light.subtract_bounce_light(radiance, self.albedo, floor)
        if clock is not None:
            clock.lap("bounce_light")
        reflectance = (corrected[self.valid] / self.scale).astype(np.float32)
        reflectance[~self.measured] = 0.0
        clipped = merged.clipped[self.valid].any(axis=-1) & self.measured
        if clock is not None:
            clock.lap("map")
        return reflectance, clipped, l_avg


@functools.lru_cache(maxsize=4)
def kernel_for(recipe: FieldRecipe) -> FieldKernel:
    """One kernel per recipe and process: the masks and maps are built once per worker."""
    return FieldKernel(recipe)


@dataclass(frozen=True)
class FieldTarget:
    """Where block tasks write: the dataset's store path and the reflectance dtype (float16 or float32)."""

    path: str
    dtype: str


def process_block(
    index: NDArray[np.int64],
    exposure: NDArray[np.float32],
    dark: NDArray[np.float32] | None,
    *,
    recipe: FieldRecipe,
    target: FieldTarget,
    cols: int,
) -> NDArray[np.float64]:
    """Read, process and store one block; returns ``(br, bc, len(SUMMARY) + len(STAGES))``: each pixel's
    summary, then the seconds of each stage (``stage_clock``; a block's reading and writing shared
    evenly by its pixels).

    The task reads its own block of ``raw/frames`` ``(E, br, bc, H, W, 3)`` from the dataset at
    ``target.path``: each raw chunk is read and decompressed once, where the task runs, and no frames
    travel through the scheduler.

    Parameters
    ----------
    index : ndarray of int, shape (br, bc)
        Flat scan-pixel index ``row * cols + col`` of each pixel of the block (where to read and write it).
    exposure : ndarray, shape (E, br, bc)
        Exposure of each frame, seconds (``telemetry/exposure``).
    dark : ndarray, shape (E, H, W, 3), or None
        Mean dark frame of each exposure, DN.
    """
    clock = StageClock()
    kernel = kernel_for(recipe)
    br, bc = index.shape
    row0, col0 = divmod(int(index[0, 0]), cols)
    where = (slice(row0, row0 + br), slice(col0, col0 + bc))
    frames = np.asarray(_opened(target.path, "raw/frames", "r")[(slice(None), *where)])
    clock.lap("read")
    n = kernel.texels
    values = np.zeros((br, bc, n, 3), dtype=np.float32)
    clipped = np.zeros((br, bc, n), dtype=bool)
    summary = np.zeros((br, bc, len(SUMMARY) + len(STAGES)))
    for i in range(br):
        for j in range(bc):
            times = np.asarray(exposure[:, i, j], dtype=np.float64)
            try:
                r, c, l_avg = kernel.pixel(frames[:, i, j], times, dark, clock)
            except InputError as exc:
                row, col = divmod(int(index[i, j]), cols)
                raise InputError(f"scan pixel ({row}, {col}): {exc}") from None
            values[i, j], clipped[i, j] = r, c
            finite = r[np.isfinite(r)]
            summary[i, j, : len(SUMMARY)] = (np.abs(finite).max(initial=0.0), c.sum(), *l_avg)
    clock.start()
    with np.errstate(over="ignore"):  # an overflow of float16 shows in the peak; the caller redoes it
        # every chunk written, zeros too: a chunk file missing later is damage (dataset_info)
        _opened(target.path, "field/reflectance", "r+")[where] = values.astype(target.dtype)
    _opened(target.path, "field/clipped", "r+")[where] = clipped
    clock.lap("write")
    summary[..., len(SUMMARY) :] = [clock.seconds[stage] / (br * bc) for stage in STAGES]
    return summary


def _opened(store: str, name: str, mode: Literal["r", "r+"]) -> zarr.Array[Any]:
    """The array ``name`` of the dataset at ``store``, every chunk written (``WRITE_ALL``), opened once
    per process and array version (1-2 ms a time saved a block): the key holds the inode, modification
    time and size of its ``zarr.json``, so an array made again at the same path (a dataset processed
    again, or written anew) is opened anew."""
    meta = (Path(store) / name / "zarr.json").stat()
    return _open_array(store, name, mode, (meta.st_ino, meta.st_mtime_ns, meta.st_size))


@functools.lru_cache(maxsize=32)
def _open_array(
    store: str, name: str, mode: Literal["r", "r+"], version: tuple[int, int, int]
) -> zarr.Array[Any]:
    del version  # the cache key only
    return zarr.open_array(store, path=name, mode=mode).with_config(WRITE_ALL)


def field_array(store: str, name: str, *, mode: Literal["r", "r+"] = "r") -> zarr.Array[Any]:
    """The array ``field/NAME`` of the dataset at ``store``."""
    node = zarr.open_group(store, mode=mode)[f"field/{name}"]
    if not isinstance(node, zarr.Array):
        raise InputError(f"{store}: field/{name} is not an array")
    return node
