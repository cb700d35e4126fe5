"""``dualstage render DATASET --env FILE|builtin:NAME [--rotate Y,P,R] [--exposure EV|auto] --out FILE``.

Relights a processed dataset (``dualstage process``) under an environment map. ``--method exact`` (the
default): every reflectance function summed against the environment resampled into the calibration's
fisheye, energy kept (docs/radiometry.md). ``--method preview``: one frame of the real-time preview, the
dataset's preview cache relit on the GPU through OpenGL in a headless EGL context (docs/preview.md).
The image is the view along the scan rays, row 0 at the top; EXR is linear radiance in the map's units
(times 2**EV with ``--exposure``, unscaled by default), PNG is 8-bit sRGB exposed automatically unless
``--exposure EV`` fixes it (the EV chosen is printed).

``--turntable FRAMES`` writes an animation instead: the environment turned about +z through 360 degrees
(from ``--rotate``), every frame an exact relight, ``--batch`` frames per pass over the field; ``--out``
``NAME.mp4`` or a sequence ``NAME_%04d.exr`` / ``.png``. Every frame has the same exposure: for 8-bit
frames by default (or with ``--exposure auto``) the automatic EV of the first pose.
"""

from __future__ import annotations

import argparse

from dualstage.processing.errors import InputError

from .progress_bar import progress_bar
from .relight_options import AUTO, add_relight_options, exposure_choice, render_image, rotation_matrix

METHODS = ("exact", "preview")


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
        "--method",
        choices=METHODS,
        default="exact",
        help="exact: the full dot product of every reflectance function with the environment (default); "
        "preview: the GPU preview's compressed transport, one frame through OpenGL (EGL, no display)",
    )
    parser.add_argument(
        "--turntable",
        type=int,
        metavar="FRAMES",
        help="write a turntable animation of FRAMES exact frames (the environment turned once about +z) "
        "to --out NAME.mp4 or NAME_%%04d.exr|png",
    )
    parser.add_argument("--fps", type=float, default=24.0, help="turntable: frames per second of the MP4")
    parser.add_argument(
        "--batch", type=int, default=12, help="turntable: frames rendered per pass over the field (memory)"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.turntable is not None:
        if args.method == "preview":
            raise InputError("--turntable renders exact frames; leave out --method preview")
        return _turntable(args)
    if args.method == "preview":
        from dualstage.app.preview.headless import render_preview  # noqa: PLC0415 (OpenGL: only when asked)

        return render_image(args, render_preview, unit="frame", desc="preview", what="relit (preview)")
    from dualstage.instrument.relight_dataset import relight_dataset  # noqa: PLC0415 (dask: 1 s to load)

    return render_image(args, relight_dataset, unit="block", desc="relighting", what="relit")


def _turntable(args: argparse.Namespace) -> int:
    from dualstage.app.turntable import check_animation_output, write_turntable  # noqa: PLC0415

    out = check_animation_output(args.out)
    start = rotation_matrix(args)
    exposure = exposure_choice(args)
    if exposure == AUTO:  # one EV for every frame (no flicker): the first pose's
        from dualstage.instrument.relight_dataset import relight_dataset  # noqa: PLC0415 (dask: 1 s to load)
        from dualstage.processing.tonemap import auto_exposure_ev  # noqa: PLC0415

        with progress_bar("exposing", "block") as progress:
            first = relight_dataset(args.dataset, args.env, rotation=start, progress=progress)
        exposure = auto_exposure_ev(first)
        print(f"{out}: exposed at {exposure:+.2f} EV (auto, from the first pose; --exposure EV fixes it)")
    with progress_bar("turntable", "frame", total=args.turntable) as progress:
        write_turntable(
            args.dataset,
            args.env,
            out,
            frames=args.turntable,
            start=start,
            exposure_ev=float(exposure),
            fps=args.fps,
            batch=args.batch,
            progress=progress,
        )
    print(f"{out}: turntable of {args.turntable} exact frames under {args.env}")
    return 0
