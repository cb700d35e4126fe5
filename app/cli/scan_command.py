"""dualstage scan: run a scan plan on an instrument (default: the virtual stage) into a dataset.

    dualstage scan [PLAN.toml] [--scene NAME] [--grid WxH] [--seed N] [--calibration FILE] --out DATASET
    dualstage scan --resume DATASET

The plan, the calibration and the instrument's limits are checked before anything moves; a bad file or
field is refused with one line naming it. Ctrl-C stops after the current point and keeps what was written;
so does a device error the runner could not retry past. Either way `dualstage scan --resume DATASET`
acquires exactly what is missing. The virtual stage is scanned with its true calibration unless
--calibration is given; real instruments need --calibration.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path
from typing import Any

from tqdm import tqdm

from dualstage.instrument.calibration import Calibration, calibration_from_dict, load_calibration
from dualstage.instrument.dataset import Dataset, Layout
from dualstage.instrument.instrument_bundle import Instrument
from dualstage.instrument.plugin import PluginKind
from dualstage.instrument.registry import PluginRegistry
from dualstage.instrument.scan_plan import ScanPlan, load_plan, plan_from_dict
from dualstage.instrument.scan_runner import ScanEvent, ScanRunner, ScanState

EXIT_DEVICE = 3
EXIT_INTERRUPTED = 130


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``scan`` command."""
    parser = subparsers.add_parser(
        "scan", help="run a scan plan into a dataset", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    parser.add_argument("plan", nargs="?", type=Path, help="scan plan (TOML); default: the built-in plan")
    parser.add_argument("--out", type=Path, help="new dataset directory")
    parser.add_argument("--resume", type=Path, metavar="DATASET", help="finish an interrupted scan")
    parser.add_argument(
        "--instrument", default="virtual-stage", help="instrument plugin (default virtual-stage)"
    )
    parser.add_argument("--scene", help="virtual stage: the scene (default glossy-sphere)")
    parser.add_argument("--seed", type=int, help="virtual stage: the noise seed")
    parser.add_argument("--grid", help="scan pixels, WIDTHxHEIGHT (overrides the plan)")
    parser.add_argument("--calibration", type=Path, help="calibration file (.toml or .json)")
    parser.add_argument(
        "--dry-run", action="store_true",
        help="check the plan, calibration and limits, print the estimate; move nothing",
    )  # fmt: skip
    parser.add_argument(
        "--option", action="append", default=[], metavar="KEY=VALUE",
        help="instrument plugin option (repeatable); VALUE is parsed as JSON when it can be",
    )  # fmt: skip
    parser.set_defaults(func=run)


def _grid(text: str) -> dict[str, int]:
    try:
        width, height = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--grid: expected WIDTHxHEIGHT such as 32x32, got {text!r}") from None
    return {"cols": width, "rows": height}


def _options(args: argparse.Namespace) -> dict[str, Any]:
    options: dict[str, Any] = {}
    for item in args.option:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--option: expected KEY=VALUE, got {item!r}")
        try:
            options[key] = json.loads(value)
        except json.JSONDecodeError:
            options[key] = value
    if args.scene is not None:
        options["scene"] = args.scene
    if args.seed is not None:
        options["seed"] = args.seed
    return options


def _calibration(
    registry: PluginRegistry, name: str, instrument: Instrument, path: Path | None
) -> Calibration:
    if path is not None:
        return load_calibration(path)
    extra = registry.spec(name, PluginKind.INSTRUMENT).extras.get("calibration")
    if extra is None:
        raise ValueError(
            f"--calibration: instrument {name!r} has no built-in calibration; give a calibration file"
        )
    return calibration_from_dict(extra(instrument), source=f"{name} calibration")


def _check(plan: ScanPlan, instrument: Instrument, calibration: Calibration) -> None:
    height, width, _ = instrument.camera.shape
    f = calibration.fisheye
    if (f.width, f.height) != (width, height):
        raise ValueError(
            f"calibration: fisheye size {f.width}x{f.height} does not match the camera's {width}x{height}"
        )
    problems = plan.problems(
        galvo=instrument.galvo.limits, camera=instrument.camera.limits, laser=instrument.laser.limits
    )
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise ValueError(f"plan: {problems[0]}{more}")


def _check_out(out: Path) -> None:
    if not out.exists() or (out.is_dir() and not any(out.iterdir())):
        return
    if (out / "journal.jsonl").exists():
        raise ValueError(
            f"--out: {out} is already a dataset: choose a new --out, or dualstage scan --resume {out}"
        )
    raise ValueError(f"--out: {out} already exists and is not an empty directory: choose a new --out")


def _new_dataset(args: argparse.Namespace) -> tuple[Dataset, Instrument, ScanPlan, Calibration] | None:
    if args.out is None and not args.dry_run:
        raise ValueError("--out: give the new dataset's directory (or --resume DATASET)")
    if args.out is not None:
        _check_out(args.out)
    overrides = _grid(args.grid) if args.grid else {}
    plan = load_plan(args.plan, overrides) if args.plan else plan_from_dict(overrides)
    registry = PluginRegistry()
    options = _options(args)
    instrument = registry.build_instrument(args.instrument, options={args.instrument: options})
    calibration = _calibration(registry, args.instrument, instrument, args.calibration)
    _check(plan, instrument, calibration)
    height, width, channels = instrument.camera.shape
    layout = Layout(
        exposures=len(plan.exposures), rows=plan.rows, cols=plan.cols, height=height, width=width,
        channels=channels, block=plan.block, dark_frames=plan.dark_frames, exposure_times=plan.exposures,
        dtype="uint8" if instrument.camera.bit_depth <= 8 else "uint16", bracket=plan.bracket,
    )  # fmt: skip
    # The Protocols carry no frame rate or slew speed: this is the exposures' own time, a lower bound.
    estimate = plan.estimate(
        frame_shape=(height, width, channels), bytes_per_sample=1 if layout.dtype == "uint8" else 2,
        frame_interval_s=0.0, move_s=0.0,
    )  # fmt: skip
    target = args.out.parent if args.out is not None and args.out.parent.exists() else Path.cwd()
    free = shutil.disk_usage(target).free
    print(f"scan: {estimate.describe()}; {free / 1e9:.1f} GB free", file=sys.stderr)
    if args.dry_run:
        print(
            "scan: dry run: the plan fits the instrument and the calibration; nothing moved", file=sys.stderr
        )
        return None
    if estimate.raw_bytes > free:
        raise ValueError(
            f"--out: {estimate.raw_bytes / 1e9:.1f} GB of raw frames will not fit in {free / 1e9:.1f} GB"
        )
    description = instrument.describe()
    description.setdefault("plugins", {}).setdefault("instrument", {})["name"] = args.instrument
    description["plugins"]["instrument"]["options"] = options
    origin, direction = calibration.rays(plan.commands()[..., 0], plan.commands()[..., 1])
    dataset = Dataset.create(
        args.out, layout, plan=plan.to_dict(), instrument=description, calibration=calibration.to_dict(),
        rays=(origin, direction),
    )  # fmt: skip
    return dataset, instrument, plan, calibration


def _resumed(path: Path) -> tuple[Dataset, Instrument, ScanPlan, Calibration]:
    dataset = Dataset.open(path, writable=True)
    plan = plan_from_dict(dataset.plan, source=f"{path}: plan")
    calibration = calibration_from_dict(dataset.calibration, source=f"{path}: calibration")
    recorded = dataset.instrument.get("plugins", {}).get("instrument", {})
    name = recorded.get("name")
    if not name:
        raise ValueError(f"{path}: the dataset does not say which instrument plugin made it")
    instrument = PluginRegistry().build_instrument(name, options={name: dict(recorded.get("options", {}))})
    return dataset, instrument, plan, calibration


def _block_frames(plan: ScanPlan, bi: int, bj: int) -> int:
    rows, cols = plan.block_slices(bi, bj)
    return (rows.stop - rows.start) * (cols.stop - cols.start)


def run(args: argparse.Namespace) -> int:
    """Create or reopen the dataset, connect, scan with a progress bar; see the module docstring."""
    if args.resume is not None:
        if args.out is not None or args.plan is not None or args.grid is not None:
            raise ValueError("--resume: give only the dataset (its plan and instrument are recorded in it)")
        dataset, instrument, plan, calibration = _resumed(args.resume)
        if dataset.is_complete():
            print(f"{args.resume}: already complete", file=sys.stderr)
            return 0
    else:
        created = _new_dataset(args)
        if created is None:
            return 0
        dataset, instrument, plan, calibration = created
    # Frames already in the dataset start the bar (as `initial`, so they do not count in its rate);
    # the bar counts scan frames, not the few dark frames.
    done = sum(_block_frames(plan, bi, bj) for _, bi, bj in dataset.done_blocks())
    bar = tqdm(
        total=plan.rows * plan.cols * len(plan.exposures), initial=done, unit="frame", desc="scanning",
        file=sys.stderr,
    )  # fmt: skip
    stopped_for: list[str] = []

    def listen(event: ScanEvent) -> None:
        if event.frame is not None:
            bar.update(1)
            if event.l_avg is not None:
                bar.set_postfix(
                    L_avg=f"{sum(event.l_avg) / 3:.3g}", sat=f"{event.saturated or 0:.2%}", refresh=False
                )
        if event.state is ScanState.PAUSED and event.message.startswith("paused:"):
            stopped_for.append(event.message)  # nobody at a command line to fix it: stop cleanly
            runner.abort()

    instrument.connect()
    runner = ScanRunner(instrument, plan, dataset, calibration, listener=listen)
    runner.start()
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
    if runner.state is ScanState.DONE:
        print(f"{dataset.path}: complete", file=sys.stderr)
        return 0
    reason = stopped_for[0] if stopped_for else runner.message
    print(f"dualstage scan: {reason}; resume with: dualstage scan --resume {dataset.path}", file=sys.stderr)
    return EXIT_DEVICE
