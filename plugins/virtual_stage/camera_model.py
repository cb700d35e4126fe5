"""The simulated sensor: wall radiance to digital numbers, with shot and read noise, clipping and vignetting.

Linear 12-bit mode: ``DN = black + round(gain * dn_per_electron * e + read)``, ``e`` photo-electrons of mean
``responsivity * V * L * t`` (``L`` radiance W m^-2 sr^-1, ``t`` seconds, ``V`` vignetting), clipped at the
full well, then at the ADC's 4095. 8-bit mode: code ``255 (e / full_well)^(1 / gamma)`` (a non-linear
response), no black level. Shot noise is exact Poisson where the mean is below ``POISSON_BELOW`` electrons
and Gaussian of the same variance above, where the two are indistinguishable at this bit depth (and the
Gaussian is much cheaper to draw; ``noise.standard_normal``). Noise comes from the
``numpy.random.Generator`` the caller passes, so a seeded generator gives identical frames.
"""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import NDArray

from dualstage.processing.fisheye import FisheyeCalibration

from .config import CameraConfig
from .noise import standard_normal
from .parallel import PARTS, pool

#: Below this mean (electrons) shot noise is drawn from the Poisson law itself.
POISSON_BELOW = 30.0


def vignetting_map(camera: CameraConfig, calib: FisheyeCalibration) -> NDArray[np.float32]:
    """Relative sensitivity per pixel, shape (H, W): ``1 - vignetting r^2`` inside the image circle."""
    rows, cols = np.mgrid[0 : calib.height, 0 : calib.width]
    r2 = ((cols + 0.5 - calib.cx) ** 2 + (rows + 0.5 - calib.cy) ** 2) / calib.radius**2
    return np.asarray(np.clip(1.0 - camera.vignetting * r2, 0.0, 1.0), dtype=np.float32)


class Sensor:
    """Exposes frames of shape (H, W, 3) from wall radiance; ``valid`` marks the image circle, (H, W)."""

    def __init__(self, camera: CameraConfig, calib: FisheyeCalibration, valid: NDArray[np.bool_]) -> None:
        self.config = camera
        self.valid = valid
        self.vignetting = vignetting_map(camera, calib)
        # electrons per second per unit radiance, zero outside the image circle
        self._sensitivity = np.where(valid, self.vignetting * camera.responsivity, 0.0).astype(np.float32)
        self.max_code = 255 if camera.bit_depth == 8 else 4095
        self._in_circle = np.flatnonzero(valid)

    def saturation_dn(self, gain: float) -> float:
        """The value a fully clipped sample reads (full well or ADC, whichever comes first)."""
        c = self.config
        if c.bit_depth == 8:
            return 255.0
        return float(min(self.max_code, c.black_level_dn + round(gain * c.dn_per_electron * c.full_well_e)))

    def full_frame(self, radiance: NDArray[np.float32]) -> NDArray[np.float32]:
        """In-circle radiance (N, 3) placed into a full frame (H, W, 3), zero outside the circle."""
        out = np.zeros((self.valid.size, 3), dtype=np.float32)
        out[self._in_circle] = radiance  # integer indices: twice as fast as the boolean mask
        return out.reshape(*self.valid.shape, 3)

    def expose(
        self, radiance: NDArray[np.float32], exposure: float, gain: float, rng: np.random.Generator | None
    ) -> tuple[NDArray[np.uint16] | NDArray[np.uint8], float]:
        """The frame and its saturated fraction from the full-frame radiance (H, W, 3), W m^-2 sr^-1.

        ``rng`` None (or ``noise = false``) gives the noiseless frame (rounded to whole codes). The rows are
        exposed in ``PARTS`` bands in parallel, each with its own generator spawned from ``rng``."""
        c = self.config
        height = self.valid.shape[0]
        dtype = np.uint8 if c.bit_depth == 8 else np.uint16
        frame = np.empty((*self.valid.shape, 3), dtype=dtype)
        bounds = np.linspace(0, height, PARTS + 1).astype(int)
        bands = [slice(int(a), int(b)) for a, b in itertools.pairwise(bounds)]
        rngs: list[np.random.Generator | None] = (
            list(rng.spawn(PARTS)) if (rng is not None and c.noise) else [None] * PARTS
        )

        def band(index: int) -> int:
            rows = bands[index]
            frame[rows] = self._expose_band(radiance[rows], rows, exposure, gain, rngs[index])
            return int(np.count_nonzero(frame[rows] >= self.saturation_dn(gain)))

        saturated = sum(pool().map(band, range(PARTS)))
        return frame, saturated / frame.size

    def _expose_band(
        self,
        radiance: NDArray[np.float32],
        rows: slice,
        exposure: float,
        gain: float,
        rng: np.random.Generator | None,
    ) -> NDArray[np.uint16] | NDArray[np.uint8]:
        c = self.config
        mean = radiance * (self._sensitivity[rows] * np.float32(exposure))[:, :, None]
        if rng is not None:
            z = standard_normal(rng, mean.shape)
            # Gaussian shot noise of variance `mean` plus read noise in one draw (exact for mean = 0) ...
            signal = np.sqrt(mean + np.float32(c.read_noise_e**2))
            signal *= z
            signal += mean
            small = (mean > 0) & (mean < POISSON_BELOW)
            if small.any():
                # ... and Poisson where the Gaussian is poor; z, still independent, gives their read noise.
                signal[small] = (
                    rng.poisson(mean[small]).astype(np.float32) + np.float32(c.read_noise_e) * z[small]
                )
        else:
            signal = mean
        np.minimum(signal, np.float32(c.full_well_e), out=signal)
        if c.bit_depth == 8:
            np.multiply(signal, np.float32(gain / c.full_well_e), out=signal)
            np.clip(signal, 0.0, 1.0, out=signal)
            codes = np.float32(255.0) * signal ** np.float32(1.0 / c.response_gamma) + np.float32(0.5)
            return codes.astype(np.uint8)
        saturation = self.saturation_dn(gain)
        signal *= np.float32(gain * c.dn_per_electron)
        signal += np.float32(c.black_level_dn + 0.5)  # + 0.5 and truncation = rounding (values are >= 0)
        np.clip(signal, 0.0, saturation + 0.25, out=signal)
        return signal.astype(np.uint16)
