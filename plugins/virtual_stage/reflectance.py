"""The exact reflectance function of one laser ray, as the stage's fisheye camera records it.

For each fisheye pixel, whose wall point ``P`` is the lighting direction it stands for, the recorded
reflectance function is the laser power arriving at the wall there per steradian seen from the centre,
over the laser power (DESIGN "Units"): from a scattering point ``x`` with intensity ``I(w) = Phi f_r cos``,

    R(P) = f_r(w_in, w) cos(theta_o) cos(theta_P) / |P - x|^2,   w = (P - x) / |P - x|,

(lengths in sphere radii, ``cos(theta_P) = w . P`` at the wall), zero where another object blocks the path.
Light that leaves the scene after mirrors and glass lands as a spot (``splat``): its power, spread by a
Gaussian of ``psf_sigma`` pixels (the lens's blur) and divided by each pixel's solid angle. Ports are black:
zero where the pixel's centre looks into one; the camera's frame (``sphere_optics``) darkens pixels that
straddle a port's edge by their covered share.
At ``x = 0`` the formula is ``f_r cos``, the reflectance function of DESIGN; the difference for ``x != 0`` is
the parallax of a finite sphere, which the real stage records too.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import erf

from dualstage.processing import fisheye
from dualstage.processing.fisheye import FisheyeCalibration, Port

from .beam import beam_rays
from .materials import Glass, Mirror
from .parallel import PARTS, pool
from .scenes import Scene
from .shapes import Ball, Disc
from .tracer import Escapes, ScatterEvents, trace

FloatArray = NDArray[np.float64]

#: Scatter events of one specular path on one object within one cell of this size (sphere radii; 14 mm at
#: the default size) are merged into one at their power-weighted centre. Seen from the wall 0.7 m away,
#: 14 mm is at most 1.2 degrees, about a fisheye pixel, and a diffuse patch's light barely depends on where
#: in it the caustic fell; it keeps a glass ball's caustic on the floor from costing one gather per beam ray.
MERGE_DISTANCE = 2e-2
CAMERA_POLE = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class PixelGeometry:
    """What every in-circle fisheye pixel sees: ``N`` pixels in row-major order of ``valid``."""

    calib: FisheyeCalibration
    valid: NDArray[np.bool_]  # (H, W) pixel centre inside the image circle
    walls: FloatArray  # (N, 3) wall point = lighting direction
    solid_angle: FloatArray  # (N,) steradians of sphere
    port: NDArray[np.bool_]  # (N,) the pixel centre looks into a port
    port_cover: NDArray[np.float32]  # (N,) share of the pixel's area that looks into a port, 0..1
    seen_object: NDArray[np.intp]  # (N,) index of the object the camera sees instead of the wall, or -1
    index_map: NDArray[np.intp]  # (H, W) position in the N pixels, or -1 outside the circle

    @classmethod
    def build(cls, calib: FisheyeCalibration, ports: tuple[Port, ...], scene: Scene) -> PixelGeometry:
        valid = fisheye.valid_mask(calib)
        rows, cols = np.nonzero(valid)
        walls = fisheye.pixel_to_direction(calib, rows + 0.5, cols + 0.5)
        omega = fisheye.solid_angle_map(calib)[valid]
        centre_mask = fisheye.port_mask(calib, ports) if ports else np.zeros(valid.shape, dtype=bool)
        cover = fisheye.port_coverage(calib, ports)[valid]
        index_map = np.full(valid.shape, -1, dtype=np.intp)
        index_map[valid] = np.arange(rows.size)
        return cls(
            calib, valid, walls, omega, centre_mask[valid], cover, camera_occlusion(scene, walls), index_map
        )

    def darken_ports(self, values: NDArray[np.float32]) -> None:
        """Scale ``values`` (N, 3) in place by the share of each pixel that sees the wall, not a port: a
        sensor integrates over the pixel (sampling the centre alone would bias where a port's edge and
        centroid appear, and the roll comes from the laser port's centroid)."""
        edge = self.port_cover > 0
        values[edge] *= (1.0 - self.port_cover[edge])[:, None]

    @property
    def wall_visible(self) -> NDArray[np.bool_]:
        """(N,) the camera sees only wall in this pixel: no object, and no part of it in a port."""
        return np.asarray((self.seen_object < 0) & (self.port_cover == 0), dtype=bool)


def camera_occlusion(scene: Scene, walls: FloatArray) -> NDArray[np.intp]:
    """For rays from the camera at the top pole to each wall point, the first object in the way, or -1."""
    seen = np.full(walls.shape[0], -1, dtype=np.intp)
    if not scene.objects:
        return seen
    span = walls - CAMERA_POLE
    length = np.linalg.norm(span, axis=1)
    direction = span / np.maximum(length, 1e-300)[:, None]
    origins = np.broadcast_to(CAMERA_POLE, walls.shape)
    distances = np.stack([o.shape.intersect(origins, direction) for o in scene.objects])
    nearest = np.argmin(distances, axis=0)
    blocked = distances[nearest, np.arange(walls.shape[0])] < length
    seen[blocked] = nearest[blocked]
    return seen


def _blocked(scene: Scene, skip: int, x: FloatArray, w: FloatArray, dist: FloatArray) -> NDArray[np.bool_]:
    """Whether segments from ``x`` along unit ``w`` (N, 3), length ``dist``, meet an object but ``skip``."""
    blocked = np.zeros(w.shape[0], dtype=bool)
    for index, obj in enumerate(scene.objects):
        if index == skip:
            continue
        shape = obj.shape
        if isinstance(shape, Ball):
            rel = x - np.asarray(shape.centre)
            b = w @ rel
            c = float(rel @ rel) - shape.radius**2
            disc = b * b - c
            near = -b - np.sqrt(np.clip(disc, 0.0, None))
            blocked |= (disc > 0) & (near > 1e-9) & (near < dist)
        elif isinstance(shape, Disc):
            n = np.asarray(shape.normal_vector)
            denom = w @ n
            with np.errstate(divide="ignore", invalid="ignore"):
                t = float((np.asarray(shape.centre) - x) @ n) / denom
            hit = x + np.where(np.isfinite(t), t, 0.0)[:, None] * w - np.asarray(shape.centre)
            inside = np.einsum("ij,ij->i", hit, hit) <= shape.radius**2
            blocked |= (t > 1e-9) & (t < dist) & inside
    return blocked


def merge_events(events: ScatterEvents) -> ScatterEvents:
    """Merge events of the same path on the same object within ``MERGE_DISTANCE`` (power-weighted means)."""
    if events.positions.shape[0] <= 1:
        return events
    cells = np.floor(events.positions / MERGE_DISTANCE).astype(np.int64)
    keys = np.column_stack([events.objects, events.paths, cells])
    _, group = np.unique(keys, axis=0, return_inverse=True)
    group = group.ravel()
    count = int(group.max()) + 1
    power = events.weights.sum(axis=1) + 1e-300

    def mean(values: FloatArray) -> FloatArray:
        out = np.zeros((count, 3))
        np.add.at(out, group, values * power[:, None])
        totals = np.bincount(group, weights=power, minlength=count)
        return out / totals[:, None]

    weights = np.zeros((count, 3))
    np.add.at(weights, group, events.weights)
    normals = mean(events.normals)
    w_in = mean(events.w_in)
    objects = np.zeros(count, dtype=np.intp)
    objects[group] = events.objects
    paths = np.zeros(count, dtype=np.int64)
    paths[group] = events.paths
    return ScatterEvents(
        mean(events.positions),
        normals / np.linalg.norm(normals, axis=1, keepdims=True),
        w_in / np.linalg.norm(w_in, axis=1, keepdims=True),
        weights,
        objects,
        paths,
    )


class ReflectanceRenderer:
    """Renders recorded reflectance functions (1/sr, per channel) over a ``PixelGeometry``.

    Parameters
    ----------
    scene : Scene
    pixels : PixelGeometry
    beam_radius : float
        1/e^2 radius of the beam, sphere radii.
    divergence : float
        Full-angle divergence of the beam, radians.
    beam_samples : int
        Rays per beam for paths through mirrors and glass.
    psf_sigma : float
        Rms blur of the lens for spots, pixels.
    """

    def __init__(
        self,
        scene: Scene,
        pixels: PixelGeometry,
        *,
        beam_radius: float,
        divergence: float,
        beam_samples: int,
        psf_sigma: float = 0.5,
    ) -> None:
        self.scene = scene
        self.pixels = pixels
        self.beam_radius = beam_radius
        self.divergence = divergence
        self.beam_samples = beam_samples
        self.psf_sigma = psf_sigma
        walls = pixels.walls.astype(np.float32)
        # The pixels in PARTS contiguous parts, gathered in parallel: numpy releases the GIL in its loops.
        n = walls.shape[0]
        bounds = np.linspace(0, n, PARTS + 1).astype(int)
        self._parts = [slice(int(a), int(b)) for a, b in itertools.pairwise(bounds)]
        self._walls = [
            (walls[part, 0].copy(), walls[part, 1].copy(), walls[part, 2].copy()) for part in self._parts
        ]

    def reflectance(self, origin: FloatArray, direction: FloatArray) -> NDArray[np.float32]:
        """The recorded reflectance function of the ray, shape (N, 3), 1/sr, float32; zero in ports."""
        origin = np.asarray(origin, dtype=np.float64)
        direction = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
        events, escapes = trace(self.scene, origin[None, :], direction[None, :], np.ones((1, 3)))
        first = self.first_material(origin, direction)
        if isinstance(first, Mirror | Glass) and self.beam_samples > 1:
            # Curved mirrors and glass spread and focus the beam: follow the whole bundle.
            o, d = beam_rays(
                origin,
                direction,
                radius=self.beam_radius,
                divergence=self.divergence,
                count=self.beam_samples,
            )
            weights = np.full((self.beam_samples, 3), 1.0 / self.beam_samples)
            events, escapes = trace(self.scene, o, d, weights)
        out = np.zeros((self.pixels.walls.shape[0], 3), dtype=np.float32)
        merged = merge_events(events)
        if merged.positions.shape[0]:

            def gather_part(index: int) -> None:
                part = out[self._parts[index]]
                for k in range(merged.positions.shape[0]):
                    part += self.gather_event(merged, k, part=index)

            list(pool().map(gather_part, range(len(self._parts))))
        if escapes.walls.shape[0]:
            out += self._splat(escapes)
        out[self.pixels.port] = 0.0  # the light that leaves through a port is never reflected
        return out

    def first_material(self, origin: FloatArray, direction: FloatArray) -> object:
        """The material the ray meets first, or None."""
        if not self.scene.objects:
            return None
        t = [float(o.shape.intersect(origin[None, :], direction[None, :])[0]) for o in self.scene.objects]
        k = int(np.argmin(t))
        return self.scene.objects[k].material if math.isfinite(t[k]) else None

    def gather_event(
        self,
        events: ScatterEvents,
        k: int,
        *,
        visibility_origin: FloatArray | None = None,
        part: int | None = None,
    ) -> NDArray[np.float32]:
        """The light of scatter event ``k`` on the wall, (N, 3), 1/sr (the formula of the module docstring).

        ``visibility_origin``: test occlusion from this point along unbounded rays instead of from the
        event to each wall point (``truth`` uses it for environments at infinity). ``part``: only the
        pixels of that part (``PARTS``), shape (n_part, 3)."""
        if part is None:
            parts = [
                self.gather_event(events, k, visibility_origin=visibility_origin, part=i)
                for i in range(PARTS)
            ]
            return np.concatenate(parts)
        x = events.positions[k]
        obj = self.scene.objects[int(events.objects[k])]
        px, py, pz = self._walls[part]
        sx, sy, sz = px - np.float32(x[0]), py - np.float32(x[1]), pz - np.float32(x[2])
        dist2 = sx * sx + sy * sy + sz * sz
        inv = 1.0 / np.sqrt(dist2)
        sx *= inv
        sy *= inv
        sz *= inv
        # cos at the wall over distance squared: (w . P) / d^2 with w = s / d.
        geometry = (sx * px + sy * py + sz * pz) / dist2
        material = obj.material
        if isinstance(material, Mirror | Glass):  # pragma: no cover - the tracer never stops on these
            raise AssertionError("specular materials do not scatter")
        lobes = material.lobes(events.normals[k], events.w_in[k], (sx, sy, sz))
        np.multiply(lobes.diffuse, geometry, out=lobes.diffuse)
        if lobes.specular is not None:
            np.multiply(lobes.specular, geometry, out=lobes.specular)
        if len(self.scene.objects) > 1:
            w = np.column_stack([sx, sy, sz]).astype(np.float64)
            if visibility_origin is None:
                hidden = _blocked(self.scene, int(events.objects[k]), x, w, (dist2 * inv).astype(np.float64))
            else:
                far = np.full(w.shape[0], np.inf)
                hidden = _blocked(self.scene, int(events.objects[k]), np.asarray(visibility_origin), w, far)
            lobes.diffuse[hidden] = 0.0
            if lobes.specular is not None:
                lobes.specular[hidden] = 0.0
        out: NDArray[np.float32] = lobes.rgb() * events.weights[k].astype(np.float32)[None, :]
        return out

    def _splat(self, escapes: Escapes) -> FloatArray:
        """Deposit escaped power as Gaussian spots of ``psf_sigma`` pixels; returns per-sr values (N, 3)."""
        calib = self.pixels.calib
        rows, cols = fisheye.direction_to_pixel(calib, escapes.walls)
        sigma = self.psf_sigma * math.sqrt(2.0)
        reach = max(2, math.ceil(3.5 * self.psf_sigma))
        offsets = np.arange(-reach, reach + 1)
        out = np.zeros((self.pixels.walls.shape[0], 3))
        height, width = self.pixels.index_map.shape
        for row, col, weight in zip(rows, cols, escapes.weights, strict=True):
            r0, c0 = math.floor(row), math.floor(col)
            rr = r0 + offsets
            cc = c0 + offsets
            wr = 0.5 * (erf((rr + 1 - row) / sigma) - erf((rr - row) / sigma))
            wc = 0.5 * (erf((cc + 1 - col) / sigma) - erf((cc - col) / sigma))
            inside_r = (rr >= 0) & (rr < height)
            inside_c = (cc >= 0) & (cc < width)
            rr, wr = rr[inside_r], wr[inside_r]
            cc, wc = cc[inside_c], wc[inside_c]
            idx = self.pixels.index_map[np.ix_(rr, cc)]
            share = np.outer(wr, wc)
            keep = idx >= 0
            np.add.at(out, idx[keep], share[keep][:, None] * weight[None, :])
        return (out / self.pixels.solid_angle[:, None]).astype(np.float32)
