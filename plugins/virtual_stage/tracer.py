"""Follows laser light through a scene: specular chains ray by ray, ending where light scatters or escapes.

A beam is a bundle of rays (shape (K, 3) origins and directions, (K, 3) weights = fraction of the laser
power per channel). Mirrors reflect; glass splits every ray into its Fresnel-reflected and refracted parts
(total internal reflection included) until the weight falls below ``min_weight`` or ``max_depth`` interfaces.
A ray that meets a diffuse or glossy surface ends in a ``ScatterEvent`` (``reflectance`` gathers its light to
the wall); a ray that meets nothing escapes to the wall (``Escapes``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .materials import Glass, Mirror, fresnel_dielectric
from .scenes import Scene
from .shapes import exit_point

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


@dataclass(frozen=True)
class ScatterEvents:
    """Hits on diffuse or glossy surfaces: positions, shading normals (facing the incoming light), the unit
    direction back toward where the light came from, weights (M, 3), the index of the object hit, and a
    code of the specular path that led there (which interfaces, reflected or refracted)."""

    positions: FloatArray
    normals: FloatArray
    w_in: FloatArray
    weights: FloatArray
    objects: IntArray
    paths: NDArray[np.int64]


@dataclass(frozen=True)
class Escapes:
    """Rays that leave the scene: origins, directions, weights (M, 3), path length so far (sphere radii),
    and the wall points they reach."""

    origins: FloatArray
    directions: FloatArray
    weights: FloatArray
    lengths: FloatArray
    walls: FloatArray


def _empty(n: int = 0) -> FloatArray:
    return np.zeros((n, 3))


def trace(
    scene: Scene,
    origins: FloatArray,
    directions: FloatArray,
    weights: FloatArray,
    *,
    max_depth: int = 16,
    min_weight: float = 1e-6,
) -> tuple[ScatterEvents, Escapes]:
    """Trace a bundle of rays through ``scene``; see the module docstring."""
    o = np.array(origins, dtype=np.float64, ndmin=2)
    d = np.array(directions, dtype=np.float64, ndmin=2)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    w = np.array(weights, dtype=np.float64, ndmin=2)
    length = np.zeros(o.shape[0])
    path = np.zeros(o.shape[0], dtype=np.int64)
    events: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray, IntArray, NDArray[np.int64]]] = []
    escapes: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray]] = []
    for _ in range(max_depth + 1):
        if o.shape[0] == 0:
            break
        if scene.objects:
            distances = np.stack([obj.shape.intersect(o, d) for obj in scene.objects])
            nearest = np.argmin(distances, axis=0)
            t = distances[nearest, np.arange(o.shape[0])]
        else:
            nearest = np.zeros(o.shape[0], dtype=np.intp)
            t = np.full(o.shape[0], np.inf)
        miss = ~np.isfinite(t)
        if miss.any():
            escapes.append((o[miss], d[miss], w[miss], length[miss]))
        hit = ~miss
        o, d, w, length, t, nearest, path = (
            o[hit],
            d[hit],
            w[hit],
            length[hit],
            t[hit],
            nearest[hit],
            path[hit],
        )
        points = o + t[:, None] * d
        length = length + t
        next_o: list[FloatArray] = []
        next_d: list[FloatArray] = []
        next_w: list[FloatArray] = []
        next_len: list[FloatArray] = []
        next_path: list[NDArray[np.int64]] = []
        for index, obj in enumerate(scene.objects):
            mine = nearest == index
            if not mine.any():
                continue
            p, dir_, wt, ln = points[mine], d[mine], w[mine], length[mine]
            # Path code: one base-64 digit per interface (object, and reflected or refracted); it wraps
            # around in int64 after ten interfaces, which only merges paths far too faint to matter.
            code = path[mine] * 64 + 2 * index + 1
            normal = obj.shape.normal(p)
            cos = np.einsum("ij,ij->i", normal, dir_)
            outside = cos < 0.0  # arriving on the side the normal points to
            facing = np.where(outside[:, None], normal, -normal)  # faces the incoming ray
            cos_i = np.abs(cos)
            material = obj.material
            if isinstance(material, Mirror):
                reflected = dir_ + 2.0 * cos_i[:, None] * facing
                next_o.append(p)
                next_d.append(reflected)
                next_w.append(wt * np.asarray(material.reflectance))
                next_len.append(ln)
                next_path.append(code)
            elif isinstance(material, Glass):
                eta = np.where(outside, material.ior, 1.0 / material.ior)  # n_transmitted / n_incident
                fresnel = fresnel_dielectric(cos_i, eta)
                reflected = dir_ + 2.0 * cos_i[:, None] * facing
                next_o.append(p)
                next_d.append(reflected)
                next_w.append(wt * fresnel[:, None])
                next_len.append(ln)
                next_path.append(code)
                through = fresnel < 1.0
                if through.any():
                    ratio = 1.0 / eta[through]
                    ci = cos_i[through]
                    cos_t = np.sqrt(np.clip(1.0 - ratio**2 * (1.0 - ci**2), 0.0, None))
                    refracted = (
                        ratio[:, None] * dir_[through] + (ratio * ci - cos_t)[:, None] * facing[through]
                    )
                    next_o.append(p[through])
                    next_d.append(refracted)
                    next_w.append(wt[through] * (1.0 - fresnel[through])[:, None])
                    next_len.append(ln[through])
                    next_path.append(code[through] + 1)
            else:
                events.append((p, facing, -dir_, wt, np.full(p.shape[0], index, dtype=np.intp), path[mine]))
        if not next_o:
            o = _empty()
            break
        o = np.concatenate(next_o)
        d = np.concatenate(next_d)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        w = np.concatenate(next_w)
        length = np.concatenate(next_len)
        path = np.concatenate(next_path)
        keep = w.max(axis=1) >= min_weight
        o, d, w, length, path = o[keep], d[keep], w[keep], length[keep], path[keep]
    # Whatever is still bouncing after max_depth interfaces is dropped (its weight is below the tolerance
    # for any realistic glass; the energy-conservation test bounds it).
    if events:
        ev = ScatterEvents(
            np.concatenate([e[0] for e in events]),
            np.concatenate([e[1] for e in events]),
            np.concatenate([e[2] for e in events]),
            np.concatenate([e[3] for e in events]),
            np.concatenate([e[4] for e in events]),
            np.concatenate([e[5] for e in events]),
        )
    else:
        ev = ScatterEvents(
            _empty(), _empty(), _empty(), _empty(), np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.int64)
        )
    if escapes:
        eo, ed, ew, el = (np.concatenate([e[i] for e in escapes]) for i in range(4))
    else:
        eo, ed, ew, el = _empty(), _empty(), _empty(), np.zeros(0)
    walls = exit_point(eo, ed) if eo.shape[0] else _empty()
    return ev, Escapes(eo, ed, ew, el + np.linalg.norm(walls - eo, axis=1) if eo.shape[0] else el, walls)
