"""Per pixel against across pixels, on windows of a densely scanned virtual stage (docs/preview.md).

    python benchmarks/preview_density.py [--scene glossy-sphere] [--pixels 32] [--pitch 120]
                                         [--window X Y] [--budget 160] [--level-weight W] [--json OUT]

A ``pixels x pixels`` window of scan pixels ``pitch`` command units apart (120: the 200 x 200 benchmark's
density over its +-12000 region), whose top-left corner is the galvo command ``(X, Y)`` (default: centred on
the ball); each pixel the virtual stage's exact reflectance function on a 256 px fisheye
(``app/cli/bench_field.py``'s field). Both schemes compress it at ``budget`` terms a pixel
(``processing.preview_compress``, ranking coefficients with ``--level-weight``, default its
``LEVEL_WEIGHT``), and each is relit on the CPU (``relight_transport``) under the builtin
sun and sky, studio and 2-degree light at ``bench relight``'s four rotations, against the exact relight
with the same lighting: one line per scheme, the worst relative L2 and p95 per map and the peak ratios.
How much the scheme across pixels gains depends on how alike neighbouring pixels are, so on the density.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from dualstage.app.cli import bench_field, bench_relight
from dualstage.instrument.calibration import calibration_from_dict
from dualstage.instrument.environment import EnvironmentMap
from dualstage.instrument.field_kernel import FieldKernel, FieldRecipe
from dualstage.instrument.plugin import PluginKind
from dualstage.instrument.registry import PluginRegistry
from dualstage.processing.preview_compress import LEVEL_WEIGHT, compress_transport
from dualstage.processing.preview_quality import quality
from dualstage.processing.preview_transport import relight_transport


def window_field(scene: str, pixels: int, pitch: float, corner: tuple[float, float] | None):
    """``(reflectance (P, N, 3) float32, BenchField without reflectance)`` of the window."""
    registry = PluginRegistry()
    options = bench_field.stage_options(scene, 256, 0)
    instrument = registry.build_instrument("virtual-stage", options={"virtual-stage": options})
    spec = registry.spec("virtual-stage", PluginKind.INSTRUMENT)
    calibration = calibration_from_dict(spec.extras["calibration"](instrument))
    source = spec.extras["truth"](instrument.describe())
    kernel = FieldKernel(FieldRecipe(json.dumps(calibration.to_dict()), 1.0, 1.0))
    valid, measured = kernel.valid, kernel.measured
    x0, y0 = corner if corner is not None else (-pixels * pitch / 2, pixels * pitch / 2)
    xs = x0 + (np.arange(pixels) + 0.5) * pitch
    ys = y0 - (np.arange(pixels) + 0.5) * pitch
    out = np.zeros((pixels * pixels, int(valid.sum()), 3), np.float32)
    for i, y in enumerate(ys):
        for j, x in enumerate(xs):
            values = source.reflectance_function(float(np.rint(x)), float(np.rint(y)))[valid]
            values[~measured] = 0.0
            out[i * pixels + j] = values
    vr, vc = np.nonzero(valid)
    texels = np.stack([vr, vc], axis=-1)
    omega = kernel.solid_angle[valid].astype(np.float64)
    return out, bench_field.BenchField(None, texels, omega, calibration, pixels, pixels, 0.0)  # type: ignore[arg-type]


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--scene", default="glossy-sphere")
    parser.add_argument("--pixels", type=int, default=32)
    parser.add_argument("--pitch", type=float, default=120.0)
    parser.add_argument("--window", type=float, nargs=2, metavar=("X", "Y"))
    parser.add_argument("--budget", type=float, default=160)
    parser.add_argument("--level-weight", type=float, default=LEVEL_WEIGHT)
    parser.add_argument("--json", type=argparse.FileType("w"))
    args = parser.parse_args()
    field, info = window_field(args.scene, args.pixels, args.pitch, args.window)
    n = args.pixels
    envs = {
        spec: EnvironmentMap.load(spec, size=bench_relight.ENVIRONMENT_SIZE)
        for spec in bench_relight.ENVIRONMENTS
    }
    lightings = {
        spec: [bench_relight._lighting(env, r, info) for r in bench_relight._rotations()]
        for spec, env in envs.items()
    }
    rows = []
    for across in (False, True):
        transport = compress_transport(
            field.reshape(n, n, -1, 3),
            info.texels,
            256,
            budget=args.budget,
            across_pixels=across,
            level_weight=args.level_weight,
        )
        row = {"scheme": "across pixels" if across else "per pixel", "terms": transport.terms}
        for spec, frames in lightings.items():
            figures = []
            for lighting in frames:
                exact = np.einsum("pnc,nc->pc", field, lighting.astype(np.float32)).astype(np.float64)
                if not exact.max() > 0:
                    continue  # the light is where no pixel of the window sees it
                figures.append(
                    quality(relight_transport(transport, lighting, info.texels), exact.reshape(n, n, 3))
                )
            row[spec] = {
                "relative_l2": max(f["relative_l2"] for f in figures),
                "p95_relative": max(f["p95_relative"] for f in figures),
                "peak_ratio": [min(f["peak_ratio"] for f in figures), max(f["peak_ratio"] for f in figures)],
            }
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.json:
        summary = {
            "scene": args.scene,
            "pixels": n,
            "pitch": args.pitch,
            "window": args.window,
            "level_weight": args.level_weight,
        }
        json.dump({**summary, "rows": rows}, args.json, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
