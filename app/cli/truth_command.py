"""``dualstage truth DATASET --env FILE|builtin:NAME [--rotate Y,P,R] [--exposure EV] --out FILE``.

For a simulated dataset: the ground truth of the virtual scene along the dataset's own rays, with the
environment on the sphere wall as the stage measures it, rendered by the instrument plugin that recorded it
(no camera, noise or bounce light). Compare it with ``dualstage render``'s image under the same options.
"""

from __future__ import annotations

import argparse

from .relight_options import add_relight_options, render_image


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``truth`` command."""
    parser = subparsers.add_parser(
        "truth",
        help="(simulated datasets) ground-truth render of the virtual scene along the dataset's rays",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_relight_options(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dualstage.instrument.truth_dataset import truth_dataset  # noqa: PLC0415 (dask: 1 s to load)

    return render_image(args, truth_dataset, unit="row", desc="rendering the truth", what="ground truth")
