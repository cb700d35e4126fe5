"""The preview schemes compared on processed datasets (docs/preview.md, "Measured").

    python benchmarks/preview_compare.py DATASET [DATASET ...] [--budget 160] [--frames 21] [--json OUT]

For each (small) dataset: the builtin studio, sun-sky and 2-degree directional maps, each at four
rotations and along a 10-degree yaw sweep in 0.5-degree steps (for flicker), resampled into the field's
fisheye; every Haar selection rule of ``processing.preview_compare`` and truncated PCA at the same
per-pixel cost and storage. Prints one line per scheme and lighting; ``--json`` writes every figure.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import zarr

from dualstage.instrument.dataset import Dataset
from dualstage.instrument.environment import EnvironmentMap
from dualstage.instrument.relight_dataset import field_fisheye
from dualstage.processing.haar import haar_size
from dualstage.processing.preview_compare import HAAR_SCHEMES, compare_previews
from dualstage.processing.rotation import euler_to_matrix

ENVIRONMENTS = ("builtin:studio", "builtin:sun-sky", "builtin:directional?angle=2")
ROTATIONS = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (2.6, 0.5, 0.0), (0.7, 0.2, -0.1))


def lightings(path: Path, frames: int) -> dict[str, np.ndarray]:
    """Radiance times solid angle per texel: ``NAME`` at the four rotations, ``NAME sweep`` along yaw."""
    dataset = Dataset.open(path)
    calib = field_fisheye(dataset)
    group = zarr.open_group(os.fspath(path), mode="r")
    texels = np.asarray(group["field/texels"][...])
    omega = np.asarray(group["field/solid_angle"][...], dtype=np.float64)

    def lighting(spec: str, angles: tuple[float, float, float]) -> np.ndarray:
        env = EnvironmentMap.load(spec, rotation=euler_to_matrix(*angles), size=256)
        return env.fisheye_radiance(calib)[texels[:, 0], texels[:, 1]] * omega[:, None]

    out = {}
    for spec in ENVIRONMENTS:
        name = spec.removeprefix("builtin:")
        out[name] = np.stack([lighting(spec, angles) for angles in ROTATIONS])
        yaws = np.radians(np.arange(frames) * 0.5)
        out[f"{name} sweep"] = np.stack([lighting(spec, (0.7 + y, 0.2, -0.1)) for y in yaws])
    return out


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("datasets", nargs="+", type=Path)
    parser.add_argument("--budget", type=int, default=160)
    parser.add_argument("--frames", type=int, default=21)
    parser.add_argument("--ranks", help="PCA ranks, comma-separated (default: budget and 4/3 budget)")
    parser.add_argument(
        "--lighting-terms", default="", help="also the lighting truncated to K terms a frame (K,K,...)"
    )
    parser.add_argument("--only-lighting", action="store_true", help="no Haar or PCA schemes")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    ranks = None if args.ranks is None else [int(r) for r in args.ranks.split(",") if r]
    results = []
    for path in args.datasets:
        group = zarr.open_group(os.fspath(path), mode="r")
        field = np.asarray(group["field/reflectance"][...])
        texels = np.asarray(group["field/texels"][...])
        calib = field_fisheye(Dataset.open(path))
        started = time.perf_counter()
        rows = compare_previews(
            field,
            texels,
            haar_size(calib.height, calib.width),
            lightings(path, args.frames),
            budget=args.budget,
            ranks=[] if args.only_lighting else ranks,
            haar=[] if args.only_lighting else HAAR_SCHEMES,
            lighting_terms=[int(k) for k in args.lighting_terms.split(",") if k],
        )
        print(
            f"{path}: {field.shape[0]}x{field.shape[1]} px, {field.shape[2]} texels, "
            f"{time.perf_counter() - started:.0f} s",
            file=sys.stderr,
        )
        for row in rows:
            row["dataset"] = str(path)
            flick = (
                ""
                if row["flicker"] is None
                else (f" flicker {row['flicker']:.4f} (exact motion {row['exact_motion']:.4f})")
            )
            terms = f"terms {row['terms_per_pixel']:6.0f} (max {row['max_terms_per_pixel']:5d})"
            peak, energy = row["peak_ratio"], row["energy_ratio"]
            print(
                f"{path.name:24s} {row['scheme']:30s} {row['lighting']:26s} {terms}"
                f" L2 {row['relative_l2']:.4f} p95 {row['p95_relative']:.3f}"
                f" peak {peak[0]:.3f}-{peak[1]:.3f} energy {energy[0]:.3f}-{energy[1]:.3f}{flick}",
                flush=True,
            )
        results += rows
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
