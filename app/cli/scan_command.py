"""dualstage scan: run a scan plan on an instrument (default: the virtual stage) into a dataset.

    dualstage scan [PLAN.toml] [--scene NAME] [--grid WxH] [--seed N] [--calibration FILE] --out DATASET
    dualstage scan [PLAN.toml] --galvo PLUGIN --camera PLUGIN --laser PLUGIN
                   [--option DEVICE.KEY=VALUE ...] --calibration FILE --out DATASET
    dualstage scan --resume DATASET

The plan, the calibration and the instrument's limits are checked before anything moves; a bad file or
field is refused with one line naming it. Ctrl-C stops after the current point and keeps what was written;
so does a device error the runner could not retry past. Either way `dualstage scan --resume DATASET`
acquires exactly what is missing. The virtual stage is scanned with its true calibration unless
--calibration is given; real instruments need --calibration.

--galvo, --camera and --laser build the instrument from three plugins, as the window's device chooser
does, each with its own options (--option camera.serial=40012345); the dataset records the three plugins
and their options, so --resume builds the same instrument again. Such an instrument is connected before
the checks (nothing moves): a real camera reports its frame size, bit depth and exposure range only then.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tqdm import tqdm

from dualstage.instrument.calibration import Calibration, load_calibration
from dualstage.instrument.engine.events import RunEvent
from dualstage.instrument.engine.states import RunState
from dualstage.instrument.instrument import Instrument
from dualstage.instrument.registry import PluginRegistry
from dualstage.instrument.scan_plan import ScanPlan, load_plan, plan_from_dict
from dualstage.instrument.scan_runner import ScanRunner
from dualstage.instrument.scan_setup import (
    ScanSetup,
    check_new_dataset_path,
    check_scan,
    check_space,
    create_scan_dataset,
    default_calibration,
    frames_done,
    free_bytes,
    reopen_scan,
    scan_dry_run,
    scan_estimate,
)

from .instrument_options import DEVICE_ROLES, InstrumentChoice, add_instrument_arguments, instrument_choice

EXIT_DEVICE = 3
EXIT_INTERRUPTED = 130


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``scan`` command."""
    parser = subparsers.add_parser(
        "scan",
        help="run a scan plan into a dataset",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("plan", nargs="?", type=Path, help="scan plan (TOML); default: the built-in plan")
    parser.add_argument("--out", type=Path, help="new dataset directory")
    parser.add_argument("--resume", type=Path, metavar="DATASET", help="finish an interrupted scan")
    add_instrument_arguments(parser, devices=True)
    parser.add_argument("--grid", help="scan pixels, WIDTHxHEIGHT (overrides the plan)")
    parser.add_argument("--calibration", type=Path, help="calibration file (.toml or .json)")
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="check the plan, calibration and limits, print the estimate; move nothing",
    )
    parser.set_defaults(func=run)


def _grid(text: str) -> dict[str, int]:
    try:
        width, height = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--grid: expected WIDTHxHEIGHT such as 32x32, got {text!r}") from None
    if width < 1 or height < 1:
        raise ValueError(f"--grid: {text}: the width and the height are counts of scan pixels, at least 1")
    return {"cols": width, "rows": height}


def _calibration(
    registry: PluginRegistry, choice: InstrumentChoice, instrument: Instrument, path: Path | None
) -> Calibration:
    if path is not None:
        return load_calibration(path)
    if choice.instrument is None:
        raise ValueError(
            "--calibration: an instrument built from --galvo, --camera and --laser has no built-in "
            "calibration; give the rig's calibration file (dualstage calibrate makes one)"
        )
    return default_calibration(registry, choice.instrument, instrument)


def _new_setup(args: argparse.Namespace) -> ScanSetup | None:
    if args.out is None and not args.dry_run:
        raise ValueError("--out: give the new dataset's directory (or --resume DATASET)")
    if args.out is not None:
        check_new_dataset_path(args.out)
    overrides = _grid(args.grid) if args.grid else {}
    plan = load_plan(args.plan, overrides) if args.plan else plan_from_dict(overrides)
    registry = PluginRegistry()
    choice = instrument_choice(args)
    instrument = choice.build(registry)
    if choice.instrument is None:
        instrument.connect()  # the devices' shapes and ranges are known once connected
    try:
        return _checked_setup(args, plan, registry, choice, instrument)
    except BaseException:
        instrument.close()
        raise


def _checked_setup(
    args: argparse.Namespace,
    plan: ScanPlan,
    registry: PluginRegistry,
    choice: InstrumentChoice,
    instrument: Instrument,
) -> ScanSetup | None:
    calibration = _calibration(registry, choice, instrument, args.calibration)
    check_scan(plan, instrument, calibration, source=str(args.plan) if args.plan else "plan")
    free = free_bytes(args.out if args.out is not None else Path.cwd())
    # --dry-run walks the scan on the engine's dry run (every move and setting checked; seconds for a
    # paper-size plan); a scan itself starts from the closed-form estimate, which equals it
    estimate = scan_estimate(plan, instrument, scan_dry_run(plan, instrument) if args.dry_run else None)
    if estimate.problems:
        raise ValueError(f"{args.plan or 'plan'}: dry run: {estimate.problems[0]}")
    print(f"scan: {estimate.describe()}; {free / 1e9:.1f} GB free", file=sys.stderr)
    if args.dry_run:
        if args.out is not None:
            check_space(plan, instrument, args.out)
        print(
            "scan: dry run: the plan fits the instrument and the calibration; nothing moved", file=sys.stderr
        )
        instrument.close()
        return None
    return create_scan_dataset(
        args.out,
        plan,
        instrument,
        calibration,
        instrument_name=choice.instrument,
        options=choice.instrument_options,
    )


def run(args: argparse.Namespace) -> int:
    """Create or reopen the dataset, connect, scan with a progress bar; see the module docstring."""
    if args.resume is not None:
        chosen = [args.instrument, *(getattr(args, role) for role in DEVICE_ROLES)]
        if args.out is not None or args.plan is not None or args.grid is not None or any(chosen):
            raise ValueError("--resume: give only the dataset (its plan and instrument are recorded in it)")
        setup = reopen_scan(args.resume)
        if setup.dataset.is_complete():
            print(f"{args.resume}: already complete", file=sys.stderr)
            return 0
    else:
        created = _new_setup(args)
        if created is None:
            return 0
        setup = created
    dataset, instrument, plan, calibration = setup.dataset, setup.instrument, setup.plan, setup.calibration
    # Frames already in the dataset start the bar (as `initial`, so they do not count in its rate);
    # the bar counts scan frames, not the few dark frames.
    done = frames_done(plan, dataset)
    bar = tqdm(
        total=plan.rows * plan.cols * len(plan.exposures),
        initial=done,
        unit="frame",
        desc="scanning",
        file=sys.stderr,
    )
    stopped_for: list[str] = []

    def listen(event: RunEvent) -> None:
        if event.frame is not None:
            bar.update(1)
            if event.l_avg is not None:
                bar.set_postfix(
                    L_avg=f"{sum(event.l_avg) / 3:.3g}", sat=f"{event.saturated or 0:.2%}", refresh=False
                )
        if event.state is RunState.PAUSED and event.reason.fault:
            stopped_for.append(event.message)  # nobody at a command line to fix it: stop cleanly
            runner.abort()

    runner = ScanRunner(instrument, plan, dataset, calibration, listener=listen)
    if not all(device.connected for device in instrument.devices()):
        instrument.connect()
    try:
        runner.start()  # DatasetLocked when another writer holds the dataset: nothing has moved
    except BaseException:
        bar.close()
        instrument.close()
        raise
    for note in runner.notes:
        print(f"dualstage scan: {note}", file=sys.stderr)
    try:
        while runner.alive:
            runner.wait(0.2)
    except KeyboardInterrupt:
        runner.abort()
        runner.wait()
        bar.close()
        instrument.close()
        print(
            f"dualstage scan: interrupted; resume with: dualstage scan --resume {dataset.path}",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    finally:
        bar.close()
        instrument.close()
    if runner.error is not None:
        raise runner.error
    if runner.state is RunState.DONE:
        print(f"{dataset.path}: complete", file=sys.stderr)
        return 0
    if stopped_for:  # the engine paused for it; with nobody here to resume, the scan was stopped
        reason = "stopped: " + stopped_for[0].removeprefix("paused: ") + "; finished blocks are kept"
    else:
        reason = runner.message
    print(f"dualstage scan: {reason}; resume with: dualstage scan --resume {dataset.path}", file=sys.stderr)
    return EXIT_DEVICE
