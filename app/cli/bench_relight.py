"""``dualstage bench relight``: the GPU preview against the exact relight, in one run.

For each scene (glossy and mirror balls by default) the benchmark builds a 200 x 200 field at a 256 x 256
fisheye from the virtual stage (``bench_field``), compresses it as ``dualstage process`` does
(``compress_transport`` at ``default_budget``), and relights it under the built-in sun and sky, the
studio and a 2-degree directional light, each at several rotations:

- the preview on this machine's OpenGL through a standalone EGL context (``GlPreviewRenderer``): frames
  per second (each frame's five passes, the GPU drained before the clock is read, median of repeats);
- the exact numpy relight of the same field (``relight_with_lighting``): seconds per frame, and the ratio;
- against exact: relative L2, the 95th-percentile per-pixel error, the peak and energy ratios over the
  brightest 0.5 % of pixels (``processing.preview_quality``), and the frame-to-frame flicker over a slow
  turn (0.5 degrees a frame).

One JSON object on stdout (the issue's floors beside the figures); progress on stderr.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dualstage.instrument.environment import EnvironmentMap
from dualstage.instrument.preview_cache import default_budget
from dualstage.processing.haar import haar_size
from dualstage.processing.preview_compress import TransportCompressor, field_blocks
from dualstage.processing.preview_quality import flicker, quality
from dualstage.processing.relight import relight_with_lighting
from dualstage.processing.rotation import euler_to_matrix

from .bench_field import BenchField, exact_field

ENVIRONMENTS = ("builtin:sun-sky", "builtin:studio", "builtin:directional?angle=2")
#: (yaw, pitch, roll) degrees of the rotations measured.
ROTATIONS_DEG = ((0.0, 0.0, 0.0), (60.0, 10.0, 0.0), (150.0, -20.0, 5.0), (250.0, 30.0, -10.0))
SWEEP_FRAMES, SWEEP_STEP_DEG = 8, 0.5
ENVIRONMENT_SIZE = 512  # lat-long height: 0.35 degrees a pixel, finer than a 256-px fisheye's texels
FLOORS = {"frames_per_second": 30.0, "relative_l2": 0.01, "p95_relative": 0.05, "peak_ratio": (0.95, 1.05)}


def register(names: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``bench relight`` to the ``bench`` sub-commands."""
    parser = names.add_parser(
        "relight",
        help="GPU preview frames per second and error against the exact relight",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--rows", type=int, default=200, help="scan rows (default 200)")
    parser.add_argument("--cols", type=int, default=200, help="scan columns (default 200)")
    parser.add_argument("--fisheye", type=int, default=256, help="fisheye pixels a side (default 256)")
    parser.add_argument(
        "--scenes", default="glossy-sphere,mirror-sphere", help="virtual scenes, comma-separated"
    )
    parser.add_argument("--budget", type=float, help="average terms a pixel (default: dualstage process's)")
    parser.add_argument("--repeats", type=int, default=10, help="timed frames per rotation (default 10)")
    parser.set_defaults(func=run)


KEYS = ("relative_l2", "p95_relative", "peak_ratio", "energy_ratio")


def _quality(preview: NDArray[np.float32], exact: NDArray[np.float64]) -> dict[str, float | None]:
    """``preview_quality.quality``, or None for every figure where the exact image is black (a small light
    that no scan pixel sees at this rotation: nothing to compare)."""
    if not np.any(exact > 0):
        return dict.fromkeys(KEYS)
    return dict(quality(preview, exact))


def _rotations() -> list[NDArray[np.float64]]:
    return [euler_to_matrix(*(math.radians(a) for a in angles)) for angles in ROTATIONS_DEG]


def _sweep() -> list[NDArray[np.float64]]:
    return [euler_to_matrix(math.radians(40.0 + k * SWEEP_STEP_DEG)) for k in range(SWEEP_FRAMES)]


def _lighting(env: EnvironmentMap, rotation: NDArray[np.float64], field: BenchField) -> NDArray[np.float64]:
    radiance = env.rotated(rotation).fisheye_radiance(field.calibration.fisheye_calibration())
    return radiance[field.texels[:, 0], field.texels[:, 1]] * field.solid_angle[:, None]


def _scene(scene: str, args: argparse.Namespace, ctx: Any) -> dict[str, Any]:
    from dualstage.app.preview.gl_preview import GlPreviewRenderer  # noqa: PLC0415 (OpenGL only here)

    field = exact_field(scene, rows=args.rows, cols=args.cols, fisheye=args.fisheye)
    pixels, texels = field.reflectance.shape[:2]
    calib = field.calibration.fisheye_calibration()
    size = haar_size(calib.height, calib.width)
    budget = args.budget or default_budget(pixels)
    print(f"bench relight: {scene}: compressing ({budget:.0f} terms a pixel) ...", file=sys.stderr)
    started = time.perf_counter()
    grid = field.reflectance.reshape(field.rows, field.cols, texels, 3)
    compressor = TransportCompressor(field.rows, field.cols, field.texels, size, budget=budget)
    for r, c, h, w in field_blocks(grid.shape, tile=compressor.tile):
        compressor.add(grid[r : r + h, c : c + w], r, c)
    transport = compressor.finish()
    compress_s = time.perf_counter() - started
    renderer = GlPreviewRenderer(ctx, transport, field.texels, field.solid_angle, calib)
    rotations, sweep = _rotations(), _sweep()
    per_env: dict[str, Any] = {}
    fps: list[float] = []
    envs = {spec: EnvironmentMap.load(spec, size=ENVIRONMENT_SIZE) for spec in ENVIRONMENTS}
    poses = [*rotations, *sweep]
    started = time.perf_counter()
    lighting = np.stack([_lighting(env, r, field) for env in envs.values() for r in poses])
    resample_s = (time.perf_counter() - started) / len(lighting)
    print(f"bench relight: {scene}: exact relights ...", file=sys.stderr)
    started = time.perf_counter()
    relight_with_lighting(field.reflectance, lighting[0])  # one frame alone: the exact method's time
    exact_s = time.perf_counter() - started
    # every frame of every map in one pass over the field (what a batch of exports does)
    exact = relight_with_lighting(field.reflectance, lighting).reshape(
        len(envs), len(poses), field.rows, field.cols, 3
    )
    for e, (spec, env) in enumerate(envs.items()):
        print(f"bench relight: {scene} under {spec}: preview ...", file=sys.stderr)
        renderer.set_environment(env)
        figures = []
        for k, rotation in enumerate(rotations):
            preview = renderer.render(rotation)
            figures.append(_quality(preview, exact[e, k]))
            fps.append(renderer.time_frame(rotation, repeats=args.repeats).frames_per_second)
        previews = np.stack([renderer.render(r) for r in sweep])
        per_env[spec] = {
            "rotations_deg": [list(a) for a in ROTATIONS_DEG],
            **{key: [None if (v := f[key]) is None else round(v, 5) for f in figures] for key in KEYS},
            "flicker": round(flicker(previews, exact[e, len(rotations) :]), 5),
            "exact_frame_change": round(
                flicker(exact[e, len(rotations) + 1 :], exact[e, len(rotations) : -1]), 5
            ),
        }
    renderer.release()

    def every(key: str) -> list[float]:
        return [v for e in per_env.values() for v in e[key] if v is not None]

    worst = {
        "relative_l2": max(every("relative_l2")),
        "p95_relative": max(every("p95_relative")),
        "peak_ratio_min": min(every("peak_ratio")),
        "peak_ratio_max": max(every("peak_ratio")),
        "energy_ratio_min": min(every("energy_ratio")),
        "flicker": max(e["flicker"] for e in per_env.values()),
        "unlit_views": sum(v is None for e in per_env.values() for v in e["relative_l2"]),
    }
    preview_fps = statistics.median(fps)
    return {
        "scene": scene,
        "field": {
            "rows": field.rows,
            "cols": field.cols,
            "texels": texels,
            "fisheye": args.fisheye,
            "gigabytes_float16": round(field.reflectance.nbytes / 1e9, 2),
            "generate_seconds": round(field.seconds, 1),
        },
        "preview_cache": {
            "terms": transport.terms,
            "terms_per_pixel": round(transport.terms / pixels, 1),
            "scheme": "across pixels" if transport.pixel_size else "per pixel",
            "kept_energy": {
                k: round(v / max(compressor.energy, 1e-300), 6) for k, v in compressor.kept_energy.items()
            },
            "megabytes": round(transport.nbytes / 1e6, 1),
            "support_megabytes": round(0 if transport.support is None else transport.support.nbytes / 1e6, 1),
            "nonnegative": transport.nonnegative,
            "seconds": round(compress_s, 1),
        },
        "preview_frames_per_second": round(preview_fps, 1),
        "preview_frames_per_second_min": round(min(fps), 1),
        "exact_seconds_per_frame": round(exact_s, 2),
        "exact_resample_seconds_per_frame": round(resample_s, 3),
        "speedup": round(exact_s * preview_fps, 1),
        "worst": worst,
        "environments": per_env,
    }


def run(args: argparse.Namespace) -> int:
    from dualstage.app.preview.gl_context import release_standalone, standalone_context  # noqa: PLC0415

    if not (2 <= args.rows <= 512 and 2 <= args.cols <= 512 and 16 <= args.fisheye <= 512):
        raise ValueError("--rows/--cols must be 2-512 and --fisheye 16-512")
    ctx = standalone_context()
    try:
        renderer = str(ctx.info["GL_RENDERER"])
        scenes = [_scene(s.strip(), args, ctx) for s in args.scenes.split(",") if s.strip()]
    finally:
        release_standalone(ctx)
    print(json.dumps({"benchmark": "relight", "renderer": renderer, "floors": FLOORS, "scenes": scenes}))
    return 0
