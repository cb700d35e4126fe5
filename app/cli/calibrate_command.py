"""dualstage calibrate: run the calibration's steps headless on an instrument; writes a calibration file.

    dualstage calibrate [--instrument NAME] [--option KEY=VALUE] [--nominal FILE] --out FILE.json

Every step needs the sphere empty and closed, and the laser able to reach the wall. On an instrument
that can move its object (the virtual stage) calibrate takes the object out before the first step and
puts it back after the last, whether the steps succeed or not; on a real rig take the object out and
close the sphere before you run it, and put the object back afterwards.
``--nominal`` is the rig's design (or last) calibration: it gives what is entered, not measured (ports,
object region, sensor constants) and the laser frame's starting guess; for an instrument plugin with a
built-in calibration (the virtual stage) the default is the plugin's own, at its default options.
Measured now: the black level and read noise (an 8-bit camera: its response, from an exposure sweep,
instead), the fisheye image circle and roll, the laser frame (the two-mirror galvo model and its pose)
together with the lens's radial correction (two terms, from the same laser spots), the flat field, the
sphere's albedo and the radiometric scale.
Each step prints its figures and its verdict against the stated tolerances (pass, warn, fail); the file
is written only when every step succeeds and none fails its tolerances. Exit status 1 otherwise.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dualstage.instrument.calibration import Calibration, load_calibration, save_calibration
from dualstage.instrument.calibration_procedure import CalibrationRun
from dualstage.instrument.calibration_steps import Verdict, judge
from dualstage.instrument.registry import PluginRegistry
from dualstage.instrument.scan_setup import default_calibration
from dualstage.instrument.sphere_contents import PUT_BACK, TAKE_OUT, contents_text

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
    contents = instrument.contents
    moved = contents is not None and contents.holds_object
    failed: list[str] = []
    try:
        if contents is None:
            say(f"the sphere must be empty and closed for every step ({PUT_BACK.lower()[:-1]} afterwards)")
        elif moved:
            say(
                f"{contents_text(contents)}: taking it out for the calibration "
                f"(on a real rig: {TAKE_OUT[:-1]}, before you run calibrate)"
            )
            contents.take_out()
        calibration = CalibrationRun(instrument, nominal)
        steps = [step.name for step in calibration.steps()]
        for k, step in enumerate(steps, start=1):
            say(f"[{k}/{len(steps)}] {step} ...")
            result = calibration.run_step(step)
            for line in result.lines:
                say(f"[{k}/{len(steps)}] {step}: {line}")
            verdict = judge(result)
            for check in verdict.checks:
                say(f"[{k}/{len(steps)}] {step}: {check.text()}")
            if verdict.verdict is Verdict.FAIL:
                failed.append(f"{step}: {verdict.failures()}")
    finally:
        try:
            if moved and contents is not None:
                contents.put_back()
                say("the object is back in the sphere")
        finally:
            instrument.close()
    if failed:
        raise ValueError(f"{args.out}: not written: {'; '.join(failed)}: see docs/operator-guide.md")
    measured = calibration.calibration(source=f"dualstage calibrate on {args.instrument}")
    save_calibration(measured, args.out)
    print(f"{args.out}: calibration written (measured: {', '.join(steps)})", file=sys.stderr)
    return 0


def say(line: str) -> None:
    print(f"calibrate: {line}", file=sys.stderr, flush=True)
