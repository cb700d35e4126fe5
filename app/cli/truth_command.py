"""``dualstage truth DATASET --env FILE|builtin:NAME [--rotate Y,P,R] [--exposure EV] [--resolution
stage|full] [--alpha] --out FILE``.

For a simulated dataset: the ground truth of the virtual scene along the dataset's own rays, with the
environment on the sphere wall as the stage measures it, rendered by the instrument plugin that recorded it
(no camera, noise or bounce light). Compare it with ``dualstage render``'s image under the same options.

--resolution stage (the default) takes the environment, where light leaves the scene (the background,
mirror and glass paths), as the stage's fisheye resolves it: what ``render`` can reproduce. --resolution
full takes it at the map's own resolution, averaged over the true laser beam (its footprint and
divergence, fractional at the object's edges): the target of a sharp background and sharp mirror and
glass paths. --alpha adds the true beam coverage (the share of each scan point's beam that meets the
object) as the image's alpha (EXR: an A channel; PNG: RGBA), with the object alone over black as the
colour (premultiplied by the coverage, the background left out), ready to composite.
"""

from __future__ import annotations

import argparse

from .progress_bar import progress_bar
from .relight_options import add_relight_options, check_output, render_image

RESOLUTIONS = ("stage", "full")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``truth`` command."""
    parser = subparsers.add_parser(
        "truth",
        help="(simulated datasets) ground-truth render of the virtual scene along the dataset's rays",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_relight_options(parser)
    parser.add_argument(
        "--resolution",
        choices=RESOLUTIONS,
        default="stage",
        help="where light leaves the scene, the environment as the stage's fisheye resolves it (stage, "
        "the default) or at the map's own resolution over the true laser beam (full)",
    )
    parser.add_argument(
        "--alpha",
        action="store_true",
        help="write the true beam coverage as the alpha channel, with the object alone over black "
        "(premultiplied) as the colour",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # dask: 1 s to load
    from dualstage.instrument.truth_dataset import truth_coverage, truth_dataset  # noqa: PLC0415

    check_output(args.out)  # before the coverage's minutes: a bad --out is refused at once
    alpha = None
    if args.alpha:
        with progress_bar("measuring the beam coverage", "row") as progress:
            alpha = truth_coverage(args.dataset, progress=progress)
    what = f"ground truth ({args.resolution} resolution)"  # render_image names the alpha (the coverage)
    return render_image(
        args,
        truth_dataset,
        unit="row",
        desc="rendering the truth",
        what=what,
        options={"resolution": args.resolution, "background": not args.alpha},
        alpha=alpha,
    )
