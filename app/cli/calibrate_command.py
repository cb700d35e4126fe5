"""dualstage calibrate: run the calibration's steps headless on an instrument; writes a calibration file.

    dualstage calibrate [--instrument NAME] [--option KEY=VALUE] [--nominal FILE] --out FILE.json

Put the instrument in calibration state first: the sphere empty and closed, the laser able to reach the
wall. ``--nominal`` is the rig's design (or last) calibration: it gives what is entered, not measured
(ports, object region, sensor constants) and the laser frame's starting guess; for an instrument plugin
with a built-in calibration (the virtual stage) the default is the plugin's own, at its default options.
Measured now: the black level and read noise (an 8-bit camera: its response, from an exposure sweep, instead),
the fisheye image circle and roll, the flat field, the sphere's albedo and the radiometric scale, and the
laser frame (the two-mirror galvo model and its pose).
The lens's radial correction is the nominal one: a lens that deviates from it puts its distortion into the
laser frame (docs/operator-guide.md). Each step prints its figures; the file is written only when all
succeed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dualstage.instrument.calibration import Calibration, load_calibration, save_calibration
from dualstage.instrument.calibration_procedure import CalibrationRun
from dualstage.instrument.registry import PluginRegistry
from dualstage.instrument.scan_setup import default_calibration

from .instrument_options import add_instrument_arguments, instrument_options


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``calibrate`` command."""
    parser = subparsers.add_parser(
        "calibrate",
        help="measure a calibration on an instrument (headless); writes a calibration file",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_instrument_arguments(parser)
    parser.add_argument("--nominal", type=Path, help="design calibration file (.json or .toml)")
    parser.add_argument("--out", type=Path, required=True, help="the calibration file to write (.json)")
    parser.set_defaults(func=run)


def _nominal(registry: PluginRegistry, name: str, path: Path | None) -> Calibration:
    if path is not None:
        return load_calibration(path)
    try:
        return default_calibration(registry, name, registry.build_instrument(name))
    except ValueError:
        raise ValueError(
            f"--nominal: instrument {name!r} has no built-in calibration: give the rig's design calibration"
        ) from None


def run(args: argparse.Namespace) -> int:
    if args.out.suffix.lower() != ".json":
        raise ValueError(f"--out: {args.out}: calibration files are written as .json")
    if not args.out.parent.exists():
        raise ValueError(f"--out: the folder {args.out.parent} does not exist")
    registry = PluginRegistry()
    nominal = _nominal(registry, args.instrument, args.nominal)
    options = {args.instrument: instrument_options(args)}
    instrument = registry.build_instrument(args.instrument, options=options)
    instrument.connect()
    try:
        calibration = CalibrationRun(instrument, nominal)
        steps = [step.name for step in calibration.steps()]
        for k, step in enumerate(steps, start=1):
            print(f"calibrate: [{k}/{len(steps)}] {step} ...", file=sys.stderr, flush=True)
            for line in calibration.run_step(step).lines:
                print(f"calibrate: [{k}/{len(steps)}] {step}: {line}", file=sys.stderr)
    finally:
        instrument.close()
    measured = calibration.calibration(source=f"dualstage calibrate on {args.instrument}")
    save_calibration(measured, args.out)
    print(f"{args.out}: calibration written (measured: {', '.join(steps)})", file=sys.stderr)
    return 0
