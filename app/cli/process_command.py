"""``dualstage process DATASET [--scheduler ADDRESS]``: HDR merge, bounce light, the reflectance field.

Reads the dataset's raw frames block by block with Dask (the threaded scheduler, or the ``dask.distributed``
scheduler at ADDRESS, whose workers must see DATASET at the same path), writes ``field/`` (docs/dataset.md,
docs/processing.md) and then the representations derived from it. Progress on stderr; a summary on stdout.
A run that was stopped (Ctrl-C, a kill, Cancel in the window) kept the blocks it finished: the next run
continues with the others, unless ``--fresh`` is given.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .progress_bar import progress_bar


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``process`` command."""
    parser = subparsers.add_parser(
        "process",
        help="HDR merge and bounce-light subtraction: a dataset's raw frames -> its reflectance field",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("dataset", metavar="DATASET", type=Path, help="a complete dataset directory")
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="dask.distributed scheduler, e.g. tcp://10.0.0.5:8786 (default: threads on this machine)",
    )
    parser.add_argument(
        "--fresh", action="store_true", help="start over instead of continuing a stopped processing"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dualstage.instrument.process_dataset import process_dataset  # noqa: PLC0415 (dask: 1 s to load)

    with progress_bar("processing", "block") as progress:
        summary = process_dataset(args.dataset, scheduler=args.scheduler, progress=progress, fresh=args.fresh)
    if summary["resumed_blocks"]:
        print(
            f"dualstage process: continued a stopped processing: {summary['resumed_blocks']} of "
            f"{summary['blocks']} blocks were done already",
            file=sys.stderr,
        )
    for line in summary["notes"]:
        print(f"dualstage process: note: {line}", file=sys.stderr)
    note = ""
    if summary["dtype"] != "float16":
        note = f"; stored as {summary['dtype']} (float16 would overflow)"
    print(
        f"{args.dataset}: field of {summary['scan_pixels']} scan pixels x {summary['texels']} texels, "
        f"{summary['raw_bytes'] / 1e6:.1f} MB raw in {summary['seconds']:.1f} s "
        f"({summary['raw_mb_per_s']} MB/s); {summary['clipped_texels']} clipped texels{note}"
    )
    return 0
