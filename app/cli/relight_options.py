"""The options ``dualstage render`` and ``dualstage truth`` share, and how both write their image.

``--env FILE|builtin:NAME``, ``--rotate YAW,PITCH,ROLL`` (degrees, as ``envmap convert``), ``--exposure
EV|auto``, ``--out FILE.exr|FILE.png``: EXR is linear radiance (float32) times 2**EV, PNG is
8-bit sRGB of that (processing.tonemap). ``auto`` picks the EV from the image itself
(``tonemap.auto_exposure_ev``, as the relighting window's *Auto*) and says which. Without ``--exposure`` an
8-bit image (PNG, and a turntable's MP4 or PNG frames) is exposed automatically, an EXR not at all (0 EV:
the radiance as it is).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dualstage.instrument.image_files import write_image
from dualstage.processing import tonemap
from dualstage.processing.errors import InputError
from dualstage.processing.rotation import euler_to_matrix

from .envmap_command import parse_rotation
from .progress_bar import progress_bar

OUTPUT_SUFFIXES = (".exr", ".png")


#: ``relight_dataset`` or ``truth_dataset``.
Renderer = Callable[..., NDArray[np.float64]]


#: ``--exposure auto``: the EV is chosen from the rendered image.
AUTO = "auto"


def _exposure(text: str) -> float | str:
    if text.strip().lower() == AUTO:
        return AUTO
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of EV or 'auto', got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number of EV, got {text!r}")
    return value


def add_relight_options(parser: argparse.ArgumentParser) -> None:
    """Add the dataset argument and ``--env``, ``--rotate``, ``--exposure``, ``--out``."""
    parser.add_argument("dataset", metavar="DATASET", type=Path, help="a dataset directory")
    parser.add_argument(
        "--env",
        required=True,
        metavar="FILE|builtin:NAME",
        help="environment map: .exr, .hdr, .png, .jpg or builtin:NAME[?key=value&...] "
        "(docs/environment-maps.md)",
    )
    parser.add_argument(
        "--rotate",
        metavar="YAW,PITCH,ROLL",
        help="rotate the environment by these angles in degrees (yaw about +z, pitch about +y, "
        "roll about +x), e.g. -90,0,0; missing values are 0",
    )
    parser.add_argument(
        "--exposure",
        type=_exposure,
        default=None,
        metavar="EV|auto",
        help="scale the image by 2**EV (e.g. -2 for a quarter); auto: the EV at which 99 %% of the image's "
        "lit pixels stay within white. Default: auto for 8-bit output (PNG, MP4), 0 for EXR (linear "
        "radiance as it is)",
    )
    parser.add_argument(
        "--out",
        required=True,
        type=Path,
        metavar="FILE",
        help="output image: .exr (linear radiance, float32) or .png (8-bit sRGB)",
    )


def exposure_choice(args: argparse.Namespace) -> float | str:
    """``--exposure`` as given (EV, or ``AUTO``); when not given, ``AUTO`` for an 8-bit ``--out`` and 0 EV
    for an EXR (``.exr``, or a sequence ``NAME_%04d.exr``), which keeps the radiance unscaled."""
    if args.exposure is not None:
        return float(args.exposure) if args.exposure != AUTO else AUTO
    return 0.0 if Path(args.out).suffix.lower() == ".exr" else AUTO


def rotation_matrix(args: argparse.Namespace) -> NDArray[np.float64] | None:
    """The ``--rotate`` matrix, or None."""
    return euler_to_matrix(*parse_rotation(args.rotate)) if args.rotate else None


def check_output(path: Path) -> Path:
    """``--out`` before the work: a known suffix in an existing folder."""
    if path.suffix.lower() not in OUTPUT_SUFFIXES:
        # An .mp4 is an animation: `render` writes one with --turntable (which does not come here).
        animation = path.suffix.lower() == ".mp4"
        hint = "; an .mp4 is written by dualstage render --turntable FRAMES" if animation else ""
        raise InputError(
            f"--out {path}: expected a .exr or .png file, got suffix {path.suffix or '(none)'!r}{hint}"
        )
    if not path.parent.is_dir():
        raise InputError(f"--out {path}: the folder {path.parent} does not exist")
    return path


def render_image(
    args: argparse.Namespace,
    render: Renderer,
    *,
    unit: str,
    desc: str,
    what: str,
    options: dict[str, Any] | None = None,
    alpha: NDArray[np.floating] | None = None,
) -> int:
    """Run ``render(dataset, env, rotation=, exposure_ev=, progress=, **options)`` with a progress bar and
    write the image to ``args.out``, with ``alpha`` (R, C) as its matte when given; shared by ``render``
    and ``truth``."""
    out = check_output(args.out)
    rotation = rotation_matrix(args)
    choice = exposure_choice(args)
    auto = choice == AUTO
    with progress_bar(desc, unit) as progress:
        image = render(
            args.dataset,
            args.env,
            rotation=rotation,
            exposure_ev=0.0 if auto else choice,
            progress=progress,
            **(options or {}),
        )
    exposure = ""
    if auto:
        ev = tonemap.auto_exposure_ev(image)
        image = image * 2.0**ev
        exposure = f" at {ev:+.2f} EV (auto{'' if args.exposure == AUTO else '; --exposure EV fixes it'})"
    note = write_image(out, image, alpha=alpha)
    if alpha is not None:
        note += "; with the matte as alpha"
    print(f"{out}: {image.shape[1]} x {image.shape[0]} {what} under {args.env}{exposure}{note}")
    return 0
