"""Setting up a scan: the checks before anything moves, the dataset it writes, and reopening one to resume.

The command line (``dualstage scan``) and the desktop application both start scans through these functions,
so a plan refused in one is refused in the other with the same words.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from dualstage.processing.bounce_light import SPHERE_TOLERANCE
from dualstage.processing.errors import InputError
from dualstage.processing.fisheye import solid_angle_map

from .calibration import Calibration, calibration_from_dict
from .dataset import Dataset, Layout
from .dataset_verify import journal_problems
from .engine.dry_run import DeviceLimits, DryRun, dry_run
from .instrument import Instrument
from .plans.raster_scan import QuickLevel, raster_scan
from .plugin import PluginKind
from .registry import PluginRegistry
from .scan_plan import Estimate, ScanPlan, plan_from_dict

DEVICE_KINDS = ("galvo", "camera", "laser")


@dataclass
class ScanSetup:
    """What a scan runs on: the dataset (open for writing), the instrument (not yet connected), plan and
    calibration, and the plugins that made the instrument as the dataset records them: ``plugins`` maps
    ``"instrument"`` (one instrument plugin) or ``"galvo"``, ``"camera"`` and ``"laser"`` to
    ``{"name": ..., "options": {...}}``."""

    dataset: Dataset
    instrument: Instrument
    plan: ScanPlan
    calibration: Calibration
    plugins: dict[str, dict[str, Any]]


def recorded_plugins(description: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """The plugins an instrument description records (``Instrument.describe()["plugins"]``), each as
    ``{"name", "options"}``; ``ValueError`` when it names neither an instrument nor all three devices."""
    plugins = description.get("plugins", {}) if isinstance(description, Mapping) else {}
    out: dict[str, dict[str, Any]] = {}
    for kind, entry in plugins.items() if isinstance(plugins, Mapping) else ():
        if isinstance(entry, Mapping) and isinstance(entry.get("name"), str) and entry["name"]:
            options = entry.get("options", {})
            out[str(kind)] = {
                "name": entry["name"],
                "options": dict(options) if isinstance(options, Mapping) else {},
            }
    if "instrument" in out:
        return {"instrument": out["instrument"]}
    if all(kind in out for kind in DEVICE_KINDS):
        return {kind: out[kind] for kind in DEVICE_KINDS}
    raise ValueError(
        "the dataset does not say which instrument plugin (or galvo, camera and laser plugins) made it"
    )


def build_recorded(registry: PluginRegistry, plugins: Mapping[str, Mapping[str, Any]]) -> Instrument:
    """A new instrument from ``recorded_plugins`` (the same plugins and options)."""
    options = {entry["name"]: dict(entry["options"]) for entry in plugins.values()}
    if "instrument" in plugins:
        return registry.build_instrument(plugins["instrument"]["name"], options=options)
    names = {kind: plugins[kind]["name"] for kind in DEVICE_KINDS}
    return registry.build_instrument(**names, options=options)


def default_calibration(registry: PluginRegistry, name: str, instrument: Instrument) -> Calibration:
    """The instrument plugin's own calibration (the virtual stage's truth); ``ValueError`` if it has none."""
    extra = registry.spec(name, PluginKind.INSTRUMENT).extras.get("calibration")
    if extra is None:
        raise ValueError(
            f"--calibration: instrument {name!r} has no built-in calibration; give a calibration file"
        )
    return calibration_from_dict(extra(instrument), source=f"{name} calibration")


def check_scan(
    plan: ScanPlan, instrument: Instrument, calibration: Calibration, *, source: str = "plan"
) -> None:
    """``ValueError`` naming the first thing that stops ``plan`` on ``instrument`` with ``calibration``;
    ``source`` names the plan in the message (its file, where it came from one)."""
    height, width, _ = instrument.camera.shape
    f = calibration.fisheye
    if (f.width, f.height) != (width, height):
        raise ValueError(
            f"calibration: fisheye size {f.width}x{f.height} does not match the camera's {width}x{height}"
        )
    # What `dualstage process` will need (processing.bounce_light): the frame holds the whole image circle,
    # so its texels' solid angles sum to 4 pi. Checked here, or a camera resized without its circle would
    # scan to the end and only then be refused.
    sphere = float(solid_angle_map(calibration.fisheye_calibration()).sum())
    if abs(sphere / (4.0 * math.pi) - 1.0) > SPHERE_TOLERANCE:
        raise ValueError(
            f"calibration: the image circle (centre {f.cx:.1f}, {f.cy:.1f}, radius {f.radius:.1f} px) does "
            f"not fit in the camera's {width}x{height} frame (its texels see {sphere:.2f} sr of the sphere's "
            "4 pi): give the camera's cx, cy and radius with its size, or calibrate"
        )
    problems = plan.problems(
        galvo=instrument.galvo.limits, camera=instrument.camera.limits, laser=instrument.laser.limits
    )
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise ValueError(f"{source}: {problems[0]}{more}")


def check_new_dataset_path(out: Path, *, field: str = "--out", resume: str | None = None) -> None:
    """``ValueError`` saying what to do when ``out`` cannot become a new dataset; ``field`` names where the
    path was given and ``resume`` how to finish an existing dataset (default: the command line's words)."""
    if not out.exists() or (out.is_dir() and not any(out.iterdir())):
        return
    if (out / "journal.jsonl").exists():
        resume = resume or f"dualstage scan --resume {out}"
        raise ValueError(f"{field}: {out} is already a dataset: choose a new {field}, or {resume}")
    raise ValueError(f"{field}: {out} already exists and is not an empty directory: choose a new {field}")


def scan_layout(plan: ScanPlan, instrument: Instrument) -> Layout:
    """The dataset layout of ``plan`` on ``instrument``'s camera."""
    height, width, channels = instrument.camera.shape
    return Layout(
        exposures=len(plan.exposures),
        rows=plan.rows,
        cols=plan.cols,
        height=height,
        width=width,
        channels=channels,
        block=plan.block,
        dark_frames=plan.dark_frames,
        exposure_times=plan.exposures,
        dtype="uint8" if instrument.camera.bit_depth <= 8 else "uint16",
        bracket=plan.bracket,
    )


def scan_dry_run(plan: ScanPlan, instrument: Instrument) -> DryRun:
    """The engine's dry run of the raster scan of ``plan`` against ``instrument``'s limits: every move,
    exposure, gain and laser power checked, the frames counted and the exposures timed (with 1 x 1 frames,
    so that a paper-size plan walks in seconds)."""
    layout = replace(scan_layout(plan, instrument), height=1, width=1)
    level = QuickLevel(np.ones(1, dtype=np.float32), 0.0)
    limits = DeviceLimits(instrument.galvo.limits, instrument.camera.limits, instrument.laser.limits)
    return dry_run(raster_scan(plan, layout, level), limits, frame_shape=(1, 1, layout.channels))


def scan_estimate(plan: ScanPlan, instrument: Instrument, walked: DryRun | None = None) -> Estimate:
    """Duration (the exposures' own time: the Protocols carry no frame rate or slew speed, so this is a
    lower bound) and raw size of ``plan`` on ``instrument``: in closed form (``ScanPlan.estimate``, in
    constant time; tests/instrument/engine/test_dry_run.py holds it equal to the dry run of a
    software-timed scan), or from ``walked``, the engine's dry run (``scan_dry_run``), with its problems
    (a hardware-timed scan's figures then count each point's dwell)."""
    height, width, channels = instrument.camera.shape
    sample = 1 if instrument.camera.bit_depth <= 8 else 2
    if walked is None:
        return plan.estimate(
            frame_shape=(height, width, channels), bytes_per_sample=sample, frame_interval_s=0.0, move_s=0.0
        )
    return Estimate(
        points=plan.rows * plan.cols,
        frames=walked.frames,
        seconds=walked.seconds,
        raw_bytes=walked.frames * height * width * channels * sample,
        darks=walked.dark_frames,
        problems=walked.problems,
    )


def free_bytes(out: Path) -> int:
    """Free space where ``out`` will be created (its nearest existing parent), bytes."""
    target = out.resolve()
    while not target.exists() and target != target.parent:
        target = target.parent
    return shutil.disk_usage(target).free


def check_space(plan: ScanPlan, instrument: Instrument, out: Path, *, field: str = "--out") -> None:
    """``ValueError`` naming ``field`` if the scan's raw frames will not fit in the free space at ``out``."""
    estimate = scan_estimate(plan, instrument)
    free = free_bytes(out)
    if estimate.raw_bytes > free:
        raise ValueError(
            f"{field}: {estimate.raw_bytes / 1e9:.2f} GB of raw frames will not fit in {free / 1e9:.2f} GB"
        )


def create_scan_dataset(
    out: Path,
    plan: ScanPlan,
    instrument: Instrument,
    calibration: Calibration,
    *,
    instrument_name: str | None,
    options: Mapping[str, Any],
    field: str = "--out",
    resume: str | None = None,
) -> ScanSetup:
    """Check everything, then create the dataset at ``out``; ``ValueError`` says what stops it.

    ``instrument_name`` and ``options`` name the instrument plugin that built ``instrument`` (None: it was
    built from galvo, camera and laser plugins, which its description records with their options).
    ``field`` and ``resume`` word the messages about ``out`` (``check_new_dataset_path``)."""
    check_new_dataset_path(out, field=field, resume=resume)
    check_scan(plan, instrument, calibration)
    check_space(plan, instrument, out, field=field)
    description = instrument.describe()
    if instrument_name is not None:
        description.setdefault("plugins", {}).setdefault("instrument", {})["name"] = instrument_name
        description["plugins"]["instrument"]["options"] = dict(options)
    plugins = recorded_plugins(description)  # a dataset that could not be resumed is refused here
    commands = plan.commands().astype(np.float64)
    origin, direction = calibration.rays(commands[..., 0], commands[..., 1])
    dataset = Dataset.create(
        out,
        scan_layout(plan, instrument),
        plan=plan.to_dict(),
        instrument=description,
        calibration=calibration.to_dict(),
        rays=(origin, direction),
    )
    return ScanSetup(dataset, instrument, plan, calibration, plugins)


def reopen_scan(path: Path, registry: PluginRegistry | None = None) -> ScanSetup:
    """An interrupted dataset, open for writing, with its recorded plan, calibration and a new instrument
    from the plugins and options that made it."""
    dataset = Dataset.open(path, writable=True)
    lost = journal_problems(dataset)
    if lost:  # without it every block reads as missing: a resume would scan them all again
        raise InputError(
            f"{path}: {lost[0]}: restore it from a copy of the dataset, or run "
            f"`dualstage verify --repair {path}` to rebuild it from the chunks on disk, then resume"
        )
    plan = plan_from_dict(dataset.plan, source=f"{path}: plan")
    calibration = calibration_from_dict(dataset.calibration, source=f"{path}: calibration")
    try:
        plugins = recorded_plugins(dataset.instrument)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    instrument = build_recorded(registry or PluginRegistry(), plugins)
    return ScanSetup(dataset, instrument, plan, calibration, plugins)


def frames_done(plan: ScanPlan, dataset: Dataset) -> int:
    """Scan frames already written (dark frames not counted)."""
    total = 0
    for _, bi, bj in dataset.done_blocks():
        rows, cols = plan.block_slices(bi, bj)
        total += (rows.stop - rows.start) * (cols.stop - cols.start)
    return total
