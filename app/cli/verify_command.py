"""``dualstage verify DATASET [--repair] [--quick] [--json]``: is every chunk there and as it was written?

Checks every chunk of every array: the chunks the journal lists as written (raw frames, dark frames and
telemetry), the field's, the preview's and the rays', each against its CRC-32C checksum (docs/dataset.md,
"Checksums"), and names each damaged one: its file, what is wrong (missing, empty, truncated, checksum
mismatch) and what it held (which scan pixels of which exposure, which field rows). ``--quick`` checks
sizes and headers only (deleted, emptied and truncated chunks, not changed bytes). Exit status 0 when the
dataset is sound, 1 when it is damaged, 2 when it cannot be read at all.

``--repair`` (holding the dataset's writer lock) makes a damaged dataset ready to be mended: damaged raw
blocks are removed and marked missing, so ``dualstage scan --resume`` takes them again; damaged field
blocks are removed and marked not done, so ``dualstage process`` makes them again; a missing journal is
rebuilt from the sound chunks on disk; half-written ``*.partial`` files are removed. It invents nothing:
what only a copy can restore (the rays, a damaged metadata file) it names and leaves.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .progress_bar import progress_bar


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``verify`` command."""
    parser = subparsers.add_parser(
        "verify",
        help="check every chunk of a dataset against its checksum; --repair marks damage to be made again",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="The dataset format and its checksums: docs/dataset.md.",
    )
    parser.add_argument("dataset", metavar="DATASET", type=Path, help="the dataset directory")
    parser.add_argument(
        "--repair",
        action="store_true",
        help="remove damaged blocks and mark them to be scanned or processed again",
    )
    parser.add_argument("--quick", action="store_true", help="sizes and headers only, no checksums")
    parser.add_argument("--json", action="store_true", help="print the report as one JSON object")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dualstage.app.models.verify_report import repair_lines, report_lines  # noqa: PLC0415
    from dualstage.instrument.dataset_repair import repair_dataset  # noqa: PLC0415
    from dualstage.instrument.dataset_verify import verify_dataset  # noqa: PLC0415

    if args.repair:
        repaired = repair_dataset(args.dataset)
        print(json.dumps(repaired.to_dict(), indent=2) if args.json else "\n".join(repair_lines(repaired)))
        return 1 if repaired.left else 0
    with progress_bar("verifying", "chunk") as progress:
        report = verify_dataset(args.dataset, quick=args.quick, progress=progress)
    print(json.dumps(report.to_dict(), indent=2) if args.json else "\n".join(report_lines(report)))
    return 0 if report.ok else 1
