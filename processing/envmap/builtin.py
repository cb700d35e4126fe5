"""Built-in procedural environment maps, addressed as ``builtin:NAME`` or ``builtin:NAME?key=value&...``.

All are lat-long maps (``size`` x ``2 size``) built from the directions of pixel centres; edges of discs and
softboxes are anti-aliased by sub-pixel sampling, and discs (sun, directional light) are then scaled so that
their energy is exactly that of the analytic disc, however small it is next to a pixel. Directions are given
as ``elevation`` (degrees above the horizon, +z up) and ``azimuth`` (degrees from +x toward +y).

===============  =====================================================================================
``white``        uniform radiance 1 (irradiance pi on any surface).
``sun-sky``      clear sky (zenith blue ~1, brighter horizon), grey-brown ground and a sun of
                 ``angle`` = 0.53 degrees diameter whose normal irradiance is 30, about six times the
                 sky's horizontal irradiance, as on a clear day (sun radiance ~4.5e5, ~3e5 x the sky).
                 Parameters ``elevation`` (35), ``azimuth`` (45), ``angle`` (0.53).
``studio``       dark room (radiance 0.02) with three rectangular softboxes: key (radiance 8), fill (2),
                 top (4).
``directional``  one disc light of ``angle`` degrees diameter (2) at ``elevation`` (45), ``azimuth`` (0),
                 black elsewhere; its radiance 1 / (pi sin^2(angle / 2)) gives *unit irradiance* on a
                 surface facing it.
``orientation``  octants coloured by the signs of (x, y, z) as (red, green, blue) high or low, grid lines
                 every 30 degrees, and labels +X, -X, +Y, -Y at those axes and +Z, -Z near the poles.
===============  =====================================================================================
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple
from urllib.parse import parse_qsl

import cv2
import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from . import layouts
from .io import read_envmap

FloatArray = NDArray[np.float64]

PREFIX = "builtin:"
DEFAULT_SIZE = 256


class LoadedEnvmap(NamedTuple):
    """An environment map and its layout, as :func:`load_envmap` returns it."""

    image: NDArray[np.float32]
    layout: str


def direction(elevation_deg: float, azimuth_deg: float) -> FloatArray:
    """Unit direction at ``elevation`` degrees above the horizon and ``azimuth`` degrees from +x toward +y."""
    el, az = math.radians(elevation_deg), math.radians(azimuth_deg)
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def _subpixel_directions(
    shape: tuple[int, int], rows: NDArray[np.int64], cols: NDArray[np.int64], n: int
) -> FloatArray:
    """Directions of ``n`` x ``n`` sub-pixel points of the given pixels, shape ``(len(rows), n*n, 3)``."""
    off = (np.arange(n) + 0.5) / n
    dr, dc = np.meshgrid(off, off, indexing="ij")
    r = rows[:, None] + dr.reshape(-1)[None, :]
    c = cols[:, None] + dc.reshape(-1)[None, :]
    return layouts.pixel_to_direction(layouts.LATLONG, shape, r, c)


def disc_coverage(
    shape: tuple[int, int], centre: FloatArray, radius: float, *, subsamples: int = 16
) -> FloatArray:
    """Fraction of each lat-long pixel covered by a disc of angular ``radius`` (radians), shape ``(H, W)``.

    The fractions are scaled so that ``sum(coverage * solid_angle_map) = 2 pi (1 - cos radius)`` exactly; a
    disc that no sub-sample hits is put whole into the pixel that contains its centre.
    """
    h, w = shape
    omega = layouts.solid_angle_map(layouts.LATLONG, shape)
    exact = 2.0 * math.pi * (1.0 - math.cos(radius))
    cos_d = layouts.direction_map(layouts.LATLONG, shape) @ centre
    # A pixel can touch the disc only if its centre is within the radius plus the pixel's own size.
    reach = radius + math.hypot(math.pi / h, 2.0 * math.pi / w)
    rows, cols = np.nonzero(cos_d >= math.cos(min(math.pi, reach)))
    coverage = np.zeros(shape)
    if rows.size:
        d = _subpixel_directions(shape, rows, cols, subsamples)
        weight = np.sin(np.arccos(np.clip(d[..., 2], -1.0, 1.0)))  # sub-sample solid angle ~ sin(theta)
        inside = (d @ centre) >= math.cos(radius)
        coverage[rows, cols] = (weight * inside).sum(axis=1) / np.maximum(weight.sum(axis=1), 1e-300)
    energy = float((coverage * omega).sum())
    if energy > 0:
        return coverage * (exact / energy)
    r, c = layouts.direction_to_pixel(layouts.LATLONG, shape, centre)
    i, j = min(int(r), h - 1), min(int(c), w - 1)
    coverage[i, j] = exact / omega[i, j]
    return coverage


def _white(shape: tuple[int, int]) -> FloatArray:
    return np.ones((*shape, 3))


def _sun_sky(
    shape: tuple[int, int], elevation: float = 35.0, azimuth: float = 45.0, angle: float = 0.53
) -> FloatArray:
    if not 0.0 <= angle < 30.0:
        raise InputError(
            f"builtin:sun-sky: angle (the sun's diameter) must be in [0, 30) degrees, got {angle}"
        )
    sun = direction(elevation, azimuth)
    d = layouts.direction_map(layouts.LATLONG, shape)
    z = d[..., 2]
    t = np.clip(1.0 - z, 0.0, 1.0) ** 2  # 0 at the zenith, 1 at the horizon
    zenith = np.array([0.30, 0.50, 1.00])
    horizon = np.array([0.95, 1.00, 1.10])
    sky = zenith + t[..., None] * (horizon - zenith)
    glow = np.exp(-np.arccos(np.clip(d @ sun, -1.0, 1.0)) / 0.25)[..., None] * np.array([1.2, 1.0, 0.7])
    sky = sky + glow
    # Ground: Lambertian, albedo 0.2, lit by the sun and (roughly) the sky's horizontal irradiance ~ pi * 1.5.
    sun_irradiance = 30.0
    ground_irradiance = sun_irradiance * max(0.0, math.sin(math.radians(elevation))) + math.pi * 1.5
    ground = np.array([0.22, 0.20, 0.17]) * ground_irradiance / math.pi
    image = np.where((z >= 0)[..., None], sky, ground)
    radius = math.radians(angle) / 2.0
    if radius > 0:
        sun_radiance = sun_irradiance / (math.pi * math.sin(radius) ** 2)
        image = image + disc_coverage(shape, sun, radius)[..., None] * (
            sun_radiance * np.array([1.0, 0.95, 0.88])
        )
    return image


def _softbox(
    shape: tuple[int, int], centre: FloatArray, width_deg: float, height_deg: float, sub: int = 4
) -> FloatArray:
    """Fraction of each pixel inside a rectangle of angular width x height facing the sphere centre.

    Only the pixels whose centre lies inside the rectangle grown by two pixels' angle on each side are
    supersampled (a few per cent of a map): a sub-pixel point is within half a pixel's diagonal of its
    pixel's centre, and the tangent-plane angles this test uses move by at most 1.2 times that for a box
    up to 60 degrees tall, so every other pixel has no point inside and is 0, as the full sum gives."""
    # Seen from the centre looking at the box, image right is centre x z (right x up = -centre).
    right = np.cross(centre, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-9:  # a box straight overhead or below: any horizontal right will do
        right = np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, centre)
    h = shape[0]
    half_width, half_height = math.radians(width_deg) / 2, math.radians(height_deg) / 2

    def inside(d: FloatArray, grow: float) -> NDArray[np.bool_]:
        depth = d @ centre
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.asarray(
                (depth > 0)
                & (np.abs((d @ right) / depth) <= math.tan(min(half_width + grow, 1.5)))
                & (np.abs((d @ up) / depth) <= math.tan(min(half_height + grow, 1.5)))
            )

    margin = 2.0 * math.pi / h  # two pixels' angle of a lat-long row
    near = inside(layouts.direction_map(layouts.LATLONG, shape), margin)
    rows, cols = np.nonzero(near)
    out = np.zeros(shape)
    out[rows, cols] = inside(_subpixel_directions(shape, rows, cols, sub), 0.0).mean(axis=1)
    return out


def _studio(shape: tuple[int, int]) -> FloatArray:
    image = np.full((*shape, 3), 0.02)
    boxes = (  # (elevation, azimuth, width, height in degrees, radiance)
        (30.0, 45.0, 40.0, 30.0, 8.0),  # key
        (15.0, 160.0, 30.0, 30.0, 2.0),  # fill
        (75.0, -90.0, 60.0, 20.0, 4.0),  # top
    )
    for el, az, wd, ht, radiance in boxes:
        frac = _softbox(shape, direction(el, az), wd, ht)
        image = image * (1.0 - frac[..., None]) + frac[..., None] * radiance
    return image


def _directional(
    shape: tuple[int, int], angle: float = 2.0, elevation: float = 45.0, azimuth: float = 0.0
) -> FloatArray:
    if not 0.0 < angle < 180.0:
        raise InputError(f"builtin:directional: angle must be in (0, 180) degrees, got {angle}")
    radius = math.radians(angle) / 2.0
    radiance = 1.0 / (math.pi * math.sin(radius) ** 2)  # unit irradiance at normal incidence
    return np.repeat(
        (disc_coverage(shape, direction(elevation, azimuth), radius) * radiance)[..., None], 3, axis=2
    )


def _orientation(shape: tuple[int, int]) -> FloatArray:
    h, w = shape
    d = layouts.direction_map(layouts.LATLONG, shape)
    image = 0.15 + 0.6 * (d > 0)
    # Grid every 30 degrees of azimuth and elevation, lines about 2 pixels wide.
    rows, _cols = layouts.pixel_centres(shape)
    elev_deg = 90.0 - 180.0 * rows / h
    azim_deg = np.degrees(np.arctan2(d[..., 1], d[..., 0]))
    px = 180.0 / h
    near_el = np.abs((elev_deg + 15.0) % 30.0 - 15.0) < px
    near_az = (
        np.abs((azim_deg + 15.0) % 30.0 - 15.0) < px
    )  # a lat-long column spans the same azimuth everywhere
    image[near_el | near_az] *= 0.35
    # OpenCV draws text only into 8-bit images: draw an outline mask and a fill mask, then composite.
    outline = np.zeros(shape, dtype=np.uint8)
    fill = np.zeros(shape, dtype=np.uint8)
    scale = max(0.3, h / 256.0)
    marks = [("+X", 0.0, 0.0), ("-X", 0.0, 180.0), ("+Y", 0.0, 90.0), ("-Y", 0.0, -90.0)]
    marks += [("+Z", 65.0, az) for az in (0.0, 90.0, 180.0, -90.0)]
    marks += [("-Z", -65.0, az) for az in (0.0, 90.0, 180.0, -90.0)]
    font = cv2.FONT_HERSHEY_SIMPLEX
    thin, thick = max(1, round(2 * scale)), max(2, round(5 * scale))
    for text, el, az in marks:
        r, c = layouts.direction_to_pixel(layouts.LATLONG, shape, direction(el, az))
        (tw, th), _ = cv2.getTextSize(text, font, scale, thin)
        for shift in (-w, 0, w):  # labels at the seam wrap around
            org = (int(c) - tw // 2 + shift, int(r) + th // 2)
            cv2.putText(outline, text, org, font, scale, 255, thick, cv2.LINE_AA)
            cv2.putText(fill, text, org, font, scale, 255, thin, cv2.LINE_AA)
        if el == 0.0:  # a dot exactly at the axis, above its label
            for shift in (-w, 0, w):
                centre = (int(c) + shift, int(r) - th)
                cv2.circle(outline, centre, max(3, round(4 * scale)), 255, -1, cv2.LINE_AA)
                cv2.circle(fill, centre, max(2, round(3 * scale)), 255, -1, cv2.LINE_AA)
    o = (outline / 255.0)[..., None]
    f = (fill / 255.0)[..., None]
    return np.asarray(image * (1.0 - o) * (1.0 - f) + f, dtype=np.float64)


_BUILDERS: dict[str, tuple[Callable[..., FloatArray], tuple[str, ...]]] = {
    "white": (_white, ()),
    "sun-sky": (_sun_sky, ("elevation", "azimuth", "angle")),
    "studio": (_studio, ()),
    "directional": (_directional, ("angle", "elevation", "azimuth")),
    "orientation": (_orientation, ()),
}


def builtin_names() -> tuple[str, ...]:
    """Names of the built-in maps, for ``builtin:NAME``."""
    return tuple(_BUILDERS)


def parse_builtin(spec: str) -> tuple[str, dict[str, float]]:
    """``"builtin:NAME?key=value&..."`` (the prefix optional) -> ``(NAME, {key: value})``, validated."""
    body = spec[len(PREFIX) :] if spec.startswith(PREFIX) else spec
    name, _, query = body.partition("?")
    if name not in _BUILDERS:
        raise InputError(f"{spec}: unknown built-in environment map {name!r}; known: {', '.join(_BUILDERS)}")
    allowed = _BUILDERS[name][1]
    params: dict[str, float] = {}
    for key, value in parse_qsl(query, keep_blank_values=True, strict_parsing=False):
        if key not in allowed:
            known = ", ".join(allowed) if allowed else "none"
            raise InputError(f"{spec}: builtin:{name} has no parameter {key!r} (parameters: {known})")
        try:
            number = float(value)
        except ValueError:
            raise InputError(f"{spec}: parameter {key} must be a number (degrees), got {value!r}") from None
        if not math.isfinite(number):
            raise InputError(f"{spec}: parameter {key} must be finite, got {value!r}")
        if key == "elevation" and not -90.0 <= number <= 90.0:  # azimuth wraps; an elevation does not
            raise InputError(
                f"{spec}: parameter elevation must be -90 to 90 degrees above the horizon, got {value}"
            )
        params[key] = number
    return name, params


def builtin_envmap(name: str, *, size: int = DEFAULT_SIZE, **params: float) -> FloatArray:
    """The built-in map ``name`` as a lat-long image of shape ``(size, 2 size, 3)``, float64 radiance."""
    if name not in _BUILDERS:
        raise InputError(f"unknown built-in environment map {name!r}; known: {', '.join(_BUILDERS)}")
    builder, allowed = _BUILDERS[name]
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise InputError(f"builtin:{name} has no parameter(s) {', '.join(unknown)}")
    shape = layouts.layout_shape(layouts.LATLONG, size)
    return builder(shape, **params)


def load_envmap(spec: str | Path, *, size: int | None = None, layout: str | None = None) -> LoadedEnvmap:
    """An environment map from a file or from ``builtin:NAME[?key=value&...]``.

    ``size`` is the lat-long height of a built-in map (default :data:`DEFAULT_SIZE`) and is ignored for
    files. ``layout`` names a file's layout where its shape cannot tell (square: angular or mirror ball);
    otherwise it is inferred (2:1 lat-long, 4:3 / 3:4 cube cross) and checked against the shape.
    """
    if isinstance(spec, str) and spec.startswith(PREFIX):
        if layout not in (None, layouts.LATLONG):
            raise InputError(f"{spec}: built-in maps are lat-long; --from {layout} does not apply to them")
        name, params = parse_builtin(spec)
        image = builtin_envmap(name, size=DEFAULT_SIZE if size is None else size, **params)
        return LoadedEnvmap(image.astype(np.float32), layouts.LATLONG)
    if isinstance(spec, str) and not Path(spec).exists() and spec.split("?")[0] in builtin_names():
        raise InputError(f"{spec}: no such file; the built-in map is written {PREFIX}{spec}")
    image32 = read_envmap(spec)
    if layout is None:
        try:
            found = layouts.infer_layout(image32.shape)
        except InputError as exc:
            raise InputError(f"{spec}: {exc}") from None
    else:
        found = layouts.check_layout(layout)
        cubes = (layouts.CUBE, layouts.CUBE_VERTICAL)
        try:
            if found in cubes:  # either cross name will do: the shape says which
                found = (
                    layouts.CUBE if 3 * image32.shape[1] == 4 * image32.shape[0] else layouts.CUBE_VERTICAL
                )
            layouts.layout_size(found, image32.shape)
        except InputError as exc:
            raise InputError(f"{spec}: {exc}") from None
    return LoadedEnvmap(image32, found)
