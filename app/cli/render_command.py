"""``dualstage render DATASET --env FILE|builtin:NAME [--rotate Y,P,R] [--exposure EV] --out FILE``.

Relights a processed dataset (``dualstage process``) under an environment map: every reflectance function
summed against the environment resampled into the calibration's fisheye, energy kept (docs/radiometry.md).
The image is the view along the scan rays, row 0 at the top; EXR is linear radiance in the map's units,
PNG is 8-bit sRGB.
"""

from __future__ import annotations

import argparse

from .relight_options import add_relight_options, render_image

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

    return render_image(args, relight_dataset, unit="block", desc="relighting", what="relit")
