"""``dualstage info DATASET [--json]``: what a dataset holds, how complete it is, and how to finish it.

The summary is a few lines to read at a glance: the scan, the frames, how much is written and what is
missing, the journal (sessions, pauses, errors), the instrument and calibration, whether the field has been
processed, and the command that resumes an unfinished scan. ``--json`` prints everything as one object:
the layout, plan, instrument, a calibration summary, the software version, completeness, the blocks done
and missing, a summary of the journal's events, the raw bytes on disk, and whether the field is processed
(``field``; ``field_state``: processed, interrupted or none), and ``integrity``: what ``dualstage verify``
finds (every chunk there and matching its checksum; ``--quick``: sizes and headers only). Exit status 0,
or 1 for a damaged dataset (as ``verify``), after the summary.
"""

from __future__ import annotations

import argparse
import json
from datetime import datetime
from pathlib import Path
from typing import Any

from dualstage.instrument.dataset import Dataset
from dualstage.instrument.dataset_info import dataset_info
from dualstage.instrument.frame_audit import frame_audit

from .info_frames import frame_audit_lines
from .progress_bar import progress_bar

#: Missing blocks named in the summary before the rest are counted.
MISSING_SHOWN = 4


def _when(stamp: str | None) -> str:
    """``2026-05-01 14:03:07 UTC`` from an ISO 8601 time; the text itself if it is not one."""
    if not stamp:
        return "-"
    try:
        return datetime.fromisoformat(stamp).strftime("%Y-%m-%d %H:%M:%S UTC")
    except ValueError:
        return stamp


def _bytes(count: float) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if count < 1000 or unit == "GB":
            return f"{count:.0f} {unit}" if unit == "B" else f"{count:.1f} {unit}"
        count /= 1000
    raise AssertionError("unreachable")


def _seconds(t: float) -> str:
    return f"{t * 1e3:g} ms" if t < 1 else f"{t:g} s"


def _matte(summary: dict[str, Any]) -> str:
    """One line of the matte and spots (``spots/``) summary."""
    points = int(summary["scan_points"])
    covered = int(summary["covered"])
    text = (
        f"object covers {covered} of {points} scan points ({100.0 * covered / max(points, 1):.0f} %, "
        f"{summary['partly_covered']} partly)"
    )
    if summary.get("unknown"):
        text += f", {summary['unknown']} unknown (the transmitted spot not seen)"
    return text + f"; {summary['spots']} mirror/glass spots at {summary['with_spots']} points"


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def _missing(info: dict[str, Any]) -> str | None:
    blocks, darks = info["blocks"], info["darks"]["missing"]
    parts = []
    if blocks["missing_count"]:
        shown = ", ".join(f"({e}, {bi}, {bj})" for e, bi, bj in blocks["missing"][:MISSING_SHOWN])
        more = blocks["missing_count"] - min(MISSING_SHOWN, len(blocks["missing"]))
        count = _plural(blocks["missing_count"], "block")
        parts.append(
            f"{count} (exposure, block row, block column): {shown}" + (f" and {more} more" if more else "")
        )
    if darks:
        parts.append(f"dark frames of exposure {', '.join(map(str, darks))}")
    return "; ".join(parts) or None


def _journal(journal: dict[str, Any]) -> str:
    pauses, errors, last = journal["pauses"], journal["errors"], journal["last"]
    text = f"started {_when(journal['started'])}, {_plural(journal['sessions'], 'session')}"
    reasons = sorted({str(p["reason"]) for p in pauses if p.get("reason")})
    text += f", {_plural(len(pauses), 'pause')}" + (f" ({'; '.join(reasons)})" if reasons else "")
    text += f", {_plural(len(errors), 'error')}"
    if errors:
        text += f" (last: {errors[-1]['message']})"
    if last is not None:
        text += f"; last event: {last['event']} at {_when(last.get('time'))}"
    return text


def _instrument(instrument: dict[str, Any]) -> str:
    """The plugin that made the instrument, or its galvo, camera and laser plugins (``galvo + camera +
    laser``), with the devices' models."""
    plugins = instrument.get("plugins", {})
    devices = [
        str(plugins[d]["name"]) for d in ("galvo", "camera", "laser") if plugins.get(d, {}).get("name")
    ]
    name = plugins.get("instrument", {}).get("name") or " + ".join(devices) or "unrecorded instrument"
    models = [
        str(instrument[d]["model"])
        for d in ("camera", "galvo", "laser")
        if isinstance(instrument.get(d), dict) and "model" in instrument[d]
    ]
    return name + (f" ({', '.join(models)})" if models else "")


def _calibration(summary: dict[str, Any]) -> str:
    fisheye = summary["fisheye"]
    text = f"version {summary['version']}"
    if {"cx", "cy", "radius"} <= fisheye.keys():
        text += f"; image circle at ({fisheye['cx']:g}, {fisheye['cy']:g}), radius {fisheye['radius']:g} px"
    return text


def format_summary(info: dict[str, Any]) -> str:
    """The human-readable summary of ``dataset_info``."""
    layout = info["layout"]
    path = info["path"]
    times = ", ".join(_seconds(t) for t in layout["exposure_times"])
    bracket = "every exposure at each point" if layout["bracket"] == "point" else "one pass per exposure"
    darks = f"; {_plural(layout['dark_frames'], 'dark frame')} per exposure" if layout["dark_frames"] else ""
    on_disk = info["raw_bytes_on_disk"]
    ratio = f", ratio {info['raw_bytes'] * info['completeness'] / on_disk:.2f}" if on_disk else ""
    frames, (br, bc), blocks = info["frames"], layout["block"], info["blocks"]
    rgb = f"{layout['height']} x {layout['width']} RGB {layout['dtype']}"
    lines = [
        f"{path}: dualstage dataset (format {info['format']}), made by dualstage {info['software_version']} "
        f"on {_when(info['created'])}",
        f"scan        {layout['cols']} x {layout['rows']} points (width x height) in {bc} x {br} blocks; "
        f"{_plural(layout['exposures'], 'exposure')} ({times}), {bracket}{darks}",
        f"frames      {rgb}; {_bytes(info['raw_bytes'])} when complete, {_bytes(on_disk)} on disk now{ratio}",
    ]
    integrity = info.get("integrity") or {}
    raw_damage = [d for d in integrity.get("damage", []) if not d["array"].startswith(("field/", "preview/"))]
    field_damage = [d for d in integrity.get("damage", []) if d["array"].startswith(("field/", "preview/"))]
    damaged = bool(raw_damage or integrity.get("problems"))
    lines += [f"DAMAGED     {problem}" for problem in integrity.get("problems", [])]
    if raw_damage:
        first = raw_damage[0]
        lines.append(
            f"DAMAGED     {_plural(len(raw_damage), 'chunk')}, e.g. {first['file']}: {first['problem']}: "
            f"{first['affects']}; dualstage verify {path} lists them and says what to do"
        )
    if info["complete"]:
        lines.append(
            f"progress    complete: all {frames['total']} frames" + (" (but damaged)" if damaged else "")
        )
    else:
        lines.append(
            f"progress    {100 * info['completeness']:.1f} % of frames "
            f"({frames['done']} of {frames['total']}); {blocks['done']} of {blocks['total']} blocks"
        )
        lines.append(f"missing     {_missing(info)}")
    if "frame_audit" in info:  # the sessions, and frames lost, discarded or taken again
        lines += frame_audit_lines(info["frame_audit"])
    lines += [
        f"journal     {_journal(info['journal'])}",
        f"instrument  {_instrument(info['instrument'])}",
        f"calibration {_calibration(info['calibration'])}",
    ]
    if field_damage:
        first = field_damage[0]
        lines.append(
            f"field       DAMAGED: {_plural(len(field_damage), 'chunk')}, e.g. {first['file']}: "
            f"{first['problem']}; dualstage verify --repair {path}, then dualstage process {path}"
        )
    elif info["field"]:
        lines.append("field       processed (field/)")
        if info.get("matte"):
            lines.append(f"matte       {_matte(info['matte'])}")
    elif info.get("field_state") == "interrupted" and info["complete"]:
        lines.append(f"field       processing was interrupted: run dualstage process {path} again")
    elif info["complete"]:
        lines.append(f"field       not processed yet: dualstage process {path}")
    else:
        lines.append("field       not processed yet (finish the scan first)")
    if info["resume"] and damaged:
        lines.append(f"resume      after dualstage verify --repair {path}: {info['resume']}")
    elif info["resume"]:
        lines.append(f"resume      {info['resume']}")
    if integrity:
        check = "sizes and headers" if integrity["quick"] else "checksums"
        state = "sound" if integrity["ok"] else "DAMAGED"
        lines.append(f"integrity   {state}: {integrity['chunks']} chunks checked ({check})")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from dualstage.instrument.dataset_verify import verify_dataset  # noqa: PLC0415

    info = dataset_info(Dataset.open(args.dataset))
    info["frame_audit"] = frame_audit(Dataset.open(args.dataset)).to_dict()
    with progress_bar("verifying", "chunk", leave=False) as progress:
        info["integrity"] = verify_dataset(args.dataset, quick=args.quick, progress=progress).to_dict()
    print(json.dumps(info, indent=2) if args.json else format_summary(info))
    return 0 if info["integrity"]["ok"] else 1


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``info`` command."""
    parser = subparsers.add_parser(
        "info",
        help="what a dataset holds, how complete it is, how to resume it",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="The dataset format: docs/dataset.md.",
    )
    parser.add_argument("dataset", type=Path, metavar="DATASET", help="the dataset directory")
    parser.add_argument("--json", action="store_true", help="print everything as one JSON object")
    parser.add_argument(
        "--quick", action="store_true", help="check the chunks' sizes and headers, not their checksums"
    )
    parser.set_defaults(func=run)
