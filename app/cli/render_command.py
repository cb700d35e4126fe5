"""``dualstage render DATASET --env FILE|builtin:NAME [--rotate Y,P,R] [--exposure EV] --out FILE``.

Relights a processed dataset (``dualstage process``) under an environment map: every reflectance function
summed against the environment resampled into the calibration's fisheye, energy kept (docs/radiometry.md).
The image is the view along the scan rays, row 0 at the top; EXR is linear radiance in the map's units,
PNG is 8-bit sRGB.
"""

from __future__ import annotations

import argparse
import sys

from tqdm import tqdm

from .relight_options import add_relight_options, check_output, rotation_matrix, write_image

METHODS = ("exact",)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``render`` command."""
    parser = subparsers.add_parser(
        "render",
        help="relight a processed dataset with an environment map; EXR or PNG out",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_relight_options(parser)
    parser.add_argument(
        "--method", choices=METHODS, default="exact",
        help="exact: the full dot product of every reflectance function with the environment (default)",
    )  # fmt: skip
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dualstage.instrument.relight_dataset import relight_dataset  # noqa: PLC0415 (dask: 1 s to load)

    out = check_output(args.out)
    rotation = rotation_matrix(args)
    with tqdm(total=0, unit="block", desc="relighting", file=sys.stderr, delay=0.5) as bar:

        def progress(done: int, total: int) -> None:
            bar.total = total
            bar.n = done
            bar.refresh()

        image = relight_dataset(
            args.dataset, args.env, rotation=rotation, exposure_ev=args.exposure, progress=progress
        )
    note = write_image(out, image)
    print(f"{out}: {image.shape[1]} x {image.shape[0]} relit under {args.env}{note}")
    return 0
