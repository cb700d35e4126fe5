"""``dualstage render DATASET --env FILE|builtin:NAME [--rotate Y,P,R] [--exposure EV|auto] --out FILE``.

Relights a processed dataset (``dualstage process``) under an environment map. ``--method exact`` (the
default): every reflectance function summed against the environment resampled into the calibration's
fisheye, energy kept (docs/radiometry.md). ``--method preview``: one frame of the real-time preview, the
dataset's preview cache relit on the GPU through OpenGL in a headless EGL context (docs/preview.md), its
background as ``--background`` says where the whole beam passed the object (mirror and glass spots and
partly covered edges as the preview relights them, blurred).
The image is the view along the scan rays, row 0 at the top; EXR is linear radiance in the map's units
(times 2**EV with ``--exposure``, unscaled by default), PNG is 8-bit sRGB exposed automatically unless
``--exposure EV`` fixes it (the EV chosen is printed).

``--background sharp|blurred|none`` (default sharp) is what becomes of the background, the laser beam that
passed the object: replaced by the environment at full resolution along the ray, weighted by ``1 - alpha``
(``--background-at infinity``, the default: the ray's direction, what a compositor's background plate
is; ``wall``: where the ray meets the sphere wall, as the stage measures its lighting), kept as the
fisheye saw it (the paper's blurred background), or removed (the object over black, premultiplied, with
the matte as alpha). ``--delta sharp|seen|blurred`` (default sharp): mirror reflections and refracted
spots relit with the environment at full resolution in their direction, and a mirror's light that went
where the stage does not see (a port, the wall the object hides) inferred from its neighbours; ``seen``:
the spots sharp, nothing inferred; ``blurred``: as the fisheye saw them.
``--alpha`` writes the matte as the image's alpha (EXR: A channel; PNG: RGBA). A dataset processed before
the matte existed has no ``spots/``: the defaults are then blurred, and the command says so.

``--turntable FRAMES`` writes an animation instead: the environment turned about +z through 360 degrees
(from ``--rotate``), every frame an exact relight, ``--batch`` frames per pass over the field; ``--out``
``NAME.mp4`` or a sequence ``NAME_%04d.exr`` / ``.png``. Every frame has the same exposure: for 8-bit
frames by default (or with ``--exposure auto``) the automatic EV of the first pose.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, Any

from dualstage.instrument.spot_choices import BACKGROUND_AT, BACKGROUNDS, DELTAS
from dualstage.processing.errors import InputError

from .progress_bar import progress_bar
from .relight_options import AUTO, add_relight_options, exposure_choice, render_image, rotation_matrix

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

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
    parser.add_argument(
        "--background",
        choices=BACKGROUNDS,
        help="sharp: the environment at full resolution along each ray where the beam passed the object "
        "(default); blurred: as the fisheye saw it; none: the object alone over black, with the matte "
        "as alpha",
    )
    parser.add_argument(
        "--background-at",
        choices=BACKGROUND_AT,
        default="infinity",
        help="sharp background: the environment at infinity along the ray (default, a compositor's plate) "
        "or on the sphere wall where the ray meets it (as the stage measures its lighting)",
    )
    parser.add_argument(
        "--delta",
        choices=DELTAS,
        help="mirror and glass spots: sharp (the environment at full resolution in their direction, and a "
        "mirror's light lost into a port or the hidden wall inferred from its neighbours: the default), "
        "seen (sharp, nothing inferred) or blurred (as the fisheye saw them)",
    )
    parser.add_argument(
        "--alpha",
        action="store_true",
        help="write the matte (the beam's coverage) as the alpha channel (EXR: A; PNG: RGBA)",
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
        if args.alpha or args.background == "none":
            raise InputError(
                "--turntable frames carry no matte; --alpha and --background none are for images"
            )
        return _turntable(args)
    if args.method == "preview":
        from dualstage.app.preview.headless import render_preview  # noqa: PLC0415 (OpenGL: only when asked)

        if args.delta not in (None, "blurred"):
            raise InputError(
                f"--delta {args.delta}: the preview relights mirror and glass spots blurred; "
                "leave out --delta or use --method exact"
            )
        if args.background_at != "infinity":
            raise InputError("--background-at wall: the preview draws the background at infinity only")
        options, alpha, note = _spot_choices(args)
        code = render_image(
            args,
            render_preview,
            unit="frame",
            desc="preview",
            what="relit (preview)",
            options={"background": options["background"]},
            alpha=alpha,
        )
        if note:
            print(note, file=sys.stderr)
        return code
    from dualstage.instrument.relight_dataset import relight_dataset  # noqa: PLC0415 (dask: 1 s to load)

    options, alpha, note = _spot_choices(args)
    code = render_image(
        args, relight_dataset, unit="block", desc="relighting", what="relit", options=options, alpha=alpha
    )
    if note:  # after the image: a render that fails says only why it failed
        print(note, file=sys.stderr)
    return code


def _spot_choices(args: argparse.Namespace) -> tuple[dict[str, Any], NDArray[np.float32] | None, str]:
    """``relight_dataset``'s background and delta options from the command line, the matte to write
    (``--alpha``, or ``--background none``) and a note: the defaults fall back to blurred for a dataset
    whose ``spots/`` is missing or stale, and the note says so."""
    from dualstage.instrument.dataset import Dataset  # noqa: PLC0415
    from dualstage.instrument.spot_lighting import dataset_alpha, spots_state  # noqa: PLC0415

    dataset = Dataset.open(args.dataset)
    have = spots_state(dataset) == "current"
    background = args.background or ("sharp" if have else "blurred")
    delta = args.delta or ("sharp" if have else "blurred")
    note = ""
    if not have and (args.background is None or args.delta is None):
        note = (
            f"{args.dataset}: no matte or spots from this field (processed before they existed, or the "
            f"field changed since): background and delta paths blurred; `dualstage process "
            f"{args.dataset}` makes them"
        )
    options = {"background": background, "background_at": args.background_at, "delta": delta}
    wants_alpha = args.alpha or background == "none"
    return options, dataset_alpha(dataset) if wants_alpha else None, note


def _turntable(args: argparse.Namespace) -> int:
    from dualstage.app.turntable import check_animation_output, write_turntable  # noqa: PLC0415

    out = check_animation_output(args.out)
    start = rotation_matrix(args)
    exposure = exposure_choice(args)
    options, _, note = _spot_choices(args)
    if exposure == AUTO:  # one EV for every frame (no flicker): the first pose's
        from dualstage.instrument.relight_dataset import relight_dataset  # noqa: PLC0415 (dask: 1 s to load)
        from dualstage.processing.tonemap import auto_exposure_ev  # noqa: PLC0415

        with progress_bar("exposing", "block") as progress:
            first = relight_dataset(args.dataset, args.env, rotation=start, progress=progress, **options)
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
            spots=options,
        )
    print(f"{out}: turntable of {args.turntable} exact frames under {args.env}")
    if note:
        print(note, file=sys.stderr)
    return 0
