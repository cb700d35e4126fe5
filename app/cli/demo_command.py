"""dualstage demo: the headless demonstration that `make run` falls back to without a display.

It relights the analytic reflectance fields of a diffuse and a mirror ball (processing/analytic_scenes.py)
under built-in environments at a few rotations, writes EXR (linear) and PNG (sRGB) images, and checks the
one result it can against truth: under uniform white light the diffuse ball returns its albedo.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from dualstage.processing import analytic_scenes, fisheye, tonemap
from dualstage.processing.envmap import envmap_to_fisheye, load_envmap, write_envmap
from dualstage.processing.relight import relight
from dualstage.processing.rotation import euler_to_matrix

ENVIRONMENTS = ("sun-sky", "studio", "orientation", "white")
YAWS_DEG = (0.0, 90.0)
ALBEDO = (0.8, 0.8, 0.8)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``demo`` command."""
    parser = subparsers.add_parser(
        "demo",
        help="headless demonstration: relight analytic balls under built-in environments",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--out", type=Path, default=Path("demo-output"), help="folder for the images")
    parser.add_argument("--pixels", type=int, default=40, help="virtual-camera pixels a side (default 40)")
    parser.add_argument("--texels", type=int, default=80, help="fisheye size, texels a side (default 80)")
    parser.set_defaults(func=run)


def _auto_exposure(image: np.ndarray) -> float:
    """EV that puts the 99th percentile of the luminance at 0.8 of display white."""
    level = float(np.percentile(image.mean(axis=-1), 99))
    return math.log2(0.8 / level) if level > 0 else 0.0


def run(args: argparse.Namespace) -> int:
    """Render every scene x environment x rotation; print where the images went and the albedo check."""
    if not 4 <= args.pixels <= 256:
        raise ValueError(f"--pixels must be between 4 and 256, got {args.pixels}")
    if not 16 <= args.texels <= 256:
        raise ValueError(f"--texels must be between 16 and 256, got {args.texels}")
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    calib = fisheye.FisheyeCalibration.centred(args.texels)
    solid_angle = fisheye.solid_angle_map(calib).reshape(-1)
    lights = {}
    for name in tqdm(ENVIRONMENTS, desc="resampling environments", unit="map"):
        loaded = load_envmap(f"builtin:{name}")
        for yaw in YAWS_DEG:
            rotation = euler_to_matrix(math.radians(yaw))
            env = envmap_to_fisheye(loaded.image, loaded.layout, calib, rotation=rotation)
            lights[(name, yaw)] = env.reshape(-1, 3)
    keys = list(lights)
    stacked = np.stack([lights[k] for k in keys])
    written = []
    albedo_error = 0.0
    for material in tqdm(("diffuse", "mirror"), desc="relighting", unit="scene"):
        field = analytic_scenes.ball_field(calib, size=args.pixels, material=material, albedo=ALBEDO)
        relit = relight(field, solid_angle, stacked)  # (E, P, 3): one pass over the field for all lights
        for (name, yaw), image in zip(keys, relit, strict=True):
            picture = image.reshape(args.pixels, args.pixels, 3)
            stem = out / f"{material}-ball_{name}_yaw{int(yaw):03d}"
            write_envmap(stem.with_suffix(".exr"), picture)
            png = tonemap.to_display_8bit(picture, exposure_ev=_auto_exposure(picture))
            if not cv2.imwrite(str(stem.with_suffix(".png")), png[..., ::-1]):
                raise OSError(f"{stem.with_suffix('.png')}: could not write the PNG")
            written.append(stem)
            if material == "diffuse" and name == "white":
                _, _, hits = analytic_scenes.ball_view(args.pixels, ball_radius=0.45)
                albedo_error = max(albedo_error, float(np.abs(picture[hits] / ALBEDO[0] - 1).max()))
    print(f"wrote {len(written)} EXR + PNG pairs to {out}/")
    print(
        "check: the diffuse ball under uniform white light returns its albedo "
        f"within {albedo_error:.2e} (relative)"
    )
    return 0
