"""The camera-response step of an 8-bit camera: an exposure sweep of the lit sphere and its response fit.

Debevec-Malik (``processing.response.calibrate_response``) needs every code seen at several exposures. The
evenly lit empty sphere is nearly a scene of one radiance: its wall spans only the vignetting (a quarter on
the virtual stage), so one frame holds a narrow band of codes, and the sweep has to move that band across
every code in steps no larger than the band itself: consecutive exposures ``ratio`` (1.25) apart. Its ends
are found from ``start`` by halving and doubling the exposure until the wall's median code is dark
(``DARK_CODE`` or less in its brightest channel) and clipped (255 in its dimmest): the sweep goes from mostly
dark to mostly clipped frames, whatever the response's gamma. Measured on perturbed virtual stages (gamma
1.8 to 2.6, 33 to 48 exposures, ``smoothness`` 30; tests/instrument/test_camera_response.py): the recovered
``ln f^-1`` within 0.011 of the truth over codes 64-192, and within 0.04 (gamma 1.8) to 0.33 (gamma 2.6) at
codes 10-20, where a code is a few electrons wide. Smoothness 10 (OpenCV's default) left 0.5-1.5 % over
codes 64-192, 100 bent the dark end; 15 exposures over the same span left up to 8 % at codes 230-245
(smoothness 10; 1-2 % at 50).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from dualstage.processing import fisheye
from dualstage.processing.response import LEVELS, calibrate_response, linearity_per_code

FloatArray = NDArray[np.float64]
R = TypeVar("R")

#: The median wall code (brightest channel) at the sweep's shortest exposure, or less.
DARK_CODE = 10
#: Codes over which the step reports how well the response linearises the sweep (the hat weight of the
#: ends is small and a code there spans a wide range of exposure).
CHECKED_CODES = slice(10, 246)
#: Halvings or doublings tried from the start exposure before the sweep takes the exposure limit.
MAX_PROBES = 24
#: How far inside the nominal image circle and outside the ports the sweep's pixels lie: the response step
#: runs before the fisheye step, and the nominal circle can be a few pixels off.
MARGIN_PX = 8


@dataclass(frozen=True)
class ExposureSweep:
    """``images`` (K, H, W, 3) uint8 of the lit sphere at ``times`` (K,) seconds, increasing."""

    times: FloatArray
    images: NDArray[np.uint8]


@dataclass(frozen=True)
class ResponseFit:
    """The inverse response and how well it linearises the sweep it came from.

    Attributes
    ----------
    response : ndarray of float32, shape (256, 3)
        ``f^-1`` per code and channel, 1 at code 128, non-decreasing.
    raised : int
        Codes (over all channels) where the fitted curve fell below the code before and was raised to it.
    linearity : ndarray of float64, shape (256,)
        Per code, the sweep's mean ``f^-1(z) / (t x) - 1`` (``linearity_per_code``); NaN for unseen codes.
    """

    response: NDArray[np.float32]
    raised: int
    linearity: FloatArray

    @property
    def checked(self) -> FloatArray:
        """``linearity`` over ``CHECKED_CODES``."""
        return self.linearity[CHECKED_CODES]


def sweep_wall(calib: fisheye.FisheyeCalibration, ports: tuple[fisheye.Port, ...]) -> NDArray[np.bool_]:
    """The wall pixels the sweep uses, (H, W): ``MARGIN_PX`` inside the circle and clear of the ports."""
    clear = fisheye.valid_mask(calib) & ~fisheye.port_mask(calib, ports)
    return np.asarray(ndimage.binary_erosion(clear, iterations=MARGIN_PX), dtype=bool)


def _median_codes(image: NDArray[np.uint8], wall: NDArray[np.bool_]) -> FloatArray:
    return np.asarray(np.median(image[wall], axis=0), dtype=np.float64)


#: A sweep's requests: yields the exposure (s) of the next frame it needs and receives that frame (H, W, 3)
#: uint8; returns its result. The calibration plan answers them with the camera (``answer_with`` in tests).
Requests = Generator[float, NDArray[np.uint8], R]


def answer_with(requests: Requests[R], take: Callable[[float], NDArray[np.uint8]]) -> R:
    """Run ``requests`` with frames from ``take(exposure)``; its result."""
    try:
        exposure = next(requests)
        while True:
            exposure = requests.send(take(exposure))
    except StopIteration as stop:
        result: R = stop.value
        return result


def sweep_range(
    wall: NDArray[np.bool_],
    *,
    start: float,
    exposure_min: float,
    exposure_max: float,
) -> Requests[tuple[float, float]]:
    """The shortest and longest exposure of the sweep (the module docstring), from the frames it asks for."""
    short = min(max(start, exposure_min), exposure_max)
    for _ in range(MAX_PROBES):
        if short <= exposure_min or _median_codes((yield short), wall).max() <= DARK_CODE:
            break
        short = max(short / 2.0, exposure_min)
    long = max(short, min(start, exposure_max))
    codes = _median_codes((yield long), wall)
    for _ in range(MAX_PROBES):
        if codes.min() >= LEVELS - 1 or long >= exposure_max:
            break
        long = min(long * 2.0, exposure_max)
        codes = _median_codes((yield long), wall)
    if codes.max() <= DARK_CODE:
        raise ValueError(
            f"response: the wall stays dark up to {long:.3g} s: check that the laser is on and lights the "
            "wall (the sphere closed, the interlock)"
        )
    if long <= short * 4.0:
        raise ValueError(
            f"response: the wall goes from dark to clipped between {short:.3g} and {long:.3g} s, too few "
            "codes for a response: check the exposure limits and that nothing but the laser lights the wall"
        )
    return short, long


def exposure_sweep(
    wall: NDArray[np.bool_],
    *,
    start: float,
    exposure_min: float,
    exposure_max: float,
    ratio: float = 1.25,
    max_exposures: int = 64,
) -> Requests[ExposureSweep]:
    """Frames from mostly dark to mostly clipped, ``ratio`` apart (at most ``max_exposures``)."""
    short, long = yield from sweep_range(
        wall, start=start, exposure_min=exposure_min, exposure_max=exposure_max
    )
    count = min(max(math.ceil(math.log(long / short) / math.log(ratio)) + 1, 10), max_exposures)
    times = np.geomspace(short, long, count)
    images = []
    for t in times:
        images.append((yield float(t)))
    return ExposureSweep(times, np.stack(images))


def fit_response(sweep: ExposureSweep, wall: NDArray[np.bool_], *, smoothness: float) -> ResponseFit:
    """``calibrate_response`` on the sweep's wall pixels, made non-decreasing (a running maximum: the
    smoothness prior can leave a dip at the ends, where few samples fall)."""
    curve = calibrate_response(sweep.images, sweep.times, smoothness=smoothness, mask=wall)
    monotone = np.maximum.accumulate(curve, axis=0)
    raised = int(np.count_nonzero(monotone > curve))
    linearity = linearity_per_code(sweep.images, sweep.times, monotone, mask=wall)
    return ResponseFit(np.asarray(monotone, dtype=np.float32), raised, linearity)
