"""Qt-free helpers of the plan editor: operator-friendly text for times, sizes and plan fields, the check
of a plan that flags every field at once, and a plan written as TOML.

Times are seconds and sizes bytes everywhere; only the text an operator reads or types carries units.
"""

from __future__ import annotations

import math
import re
import shutil
from dataclasses import dataclass, field
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

import tomli_w
from pydantic import BaseModel

from dualstage.instrument.limits import CameraLimits, GalvoLimits, LaserLimits
from dualstage.instrument.scan_plan import Region, ScanPlan, load_plan, plan_from_dict
from dualstage.processing.errors import InputError

MICRO = "\u00b5"  # MICRO SIGN, as a keyboard types it; GREEK SMALL LETTER MU is accepted too
#: Power of ten of each prefix a typed time may carry.
_PREFIXES = {"": 0, "m": -3, "u": -6, MICRO: -6, "\u03bc": -6, "n": -9, "p": -12}
_TIME = re.compile(r"\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*([munp\u00b5\u03bc]?)(s?)\s*")
TIME_HELP = (
    "seconds (0.004, 2e-7) or a number and a unit: 200n, 500u, 4m, 32m, 0.2 \u00b5s, 4 ms, 1 s "
    "(p, n, u or \u00b5, m; the s is optional; a decimal point, not a comma)"
)


def parse_seconds(text: str) -> float:
    """The time ``text`` says, in seconds: ``"2e-7"``, ``"200n"``, ``"0.2 µs"``, ``"4 ms"``, ``"1 s"``.

    Decimal arithmetic makes ``"200n"`` exactly the float ``2e-7`` (as ``200 * 1e-9`` is not).
    ``ValueError`` saying what is accepted for anything else, or for a time too large to hold.
    """
    match = _TIME.fullmatch(text)
    if match is None:
        raise ValueError(f"{text.strip()!r} is not a time: write {TIME_HELP}")
    number, prefix, _ = match.groups()
    try:
        seconds = float(Decimal(number).scaleb(_PREFIXES[prefix]))
    except InvalidOperation:  # pragma: no cover - the pattern only lets numbers through
        raise ValueError(f"{text.strip()!r} is not a time: write {TIME_HELP}") from None
    if not math.isfinite(seconds):
        raise ValueError(f"{text.strip()!r} is too large to be an exposure time")
    return seconds


def format_seconds(seconds: float) -> str:
    """``seconds`` with the largest prefix that keeps the number at least 1: ``2e-7`` -> ``"200 ns"``.

    ``parse_seconds`` reads the text back to exactly the same float (both sides are decimal).
    """
    if not (math.isfinite(seconds) and seconds > 0):
        return repr(seconds)
    prefix, power = next(
        (p, k)
        for p, k in (("", 0), ("m", -3), (MICRO, -6), ("n", -9), ("p", -12))
        if seconds >= 10.0**k or p == "p"
    )
    number = Decimal(repr(seconds)).scaleb(-power).normalize()
    return f"{number:f} {prefix}s"


def parse_exposures(text: str) -> tuple[float, ...]:
    """The comma-separated times in ``text``, seconds (empty text: no exposures, which the plan refuses).

    ``ValueError`` naming the entry, ``"exposures[1]: ..."``, for one that is empty or not a time.
    """
    if not text.strip():
        return ()
    out = []
    for k, item in enumerate(text.split(",")):
        if not item.strip():
            raise ValueError(f"exposures[{k}]: empty: separate the exposure times with single commas")
        try:
            out.append(parse_seconds(item))
        except ValueError as exc:
            raise ValueError(f"exposures[{k}]: {exc}") from None
    return tuple(out)


def format_exposures(exposures: tuple[float, ...]) -> str:
    return ", ".join(format_seconds(t) for t in exposures)


def format_bytes(size: float) -> str:
    """``size`` bytes in decimal units, as disks are sold: ``"12.3 GB"``."""
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if size >= scale:
            return f"{size / scale:.1f} {unit}"
    return f"{size:.0f} B"


def nearest_existing(path: Path) -> Path:
    """``path``, or its nearest parent that exists (where a new dataset directory would be made)."""
    current = path.absolute()
    while not current.exists() and current != current.parent:
        current = current.parent
    return current


# --- plan fields ---------------------------------------------------------------------------------------
FIELDS = tuple(ScanPlan.model_fields)
#: What each input of the form means, in the units it shows (docs/operator-guide.md), by dotted path.
FIELD_HELP = {
    "rows": "Scan pixels down: the relit image's height",
    "cols": "Scan pixels across: the relit image's width",
    "order": "raster: every line left to right; serpentine: every other line right to left",
    "block": "Scan pixels per storage chunk, rows \u00d7 columns: the unit of crash safety",
    "region": "An edge of the scanned rectangle, galvo command units (-32768..32767); row 0 at the top",
    "exposures": f"The HDR bracket, comma separated; each exposure in {TIME_HELP}",
    "bracket": "pass: one full pass per exposure (as in the paper); point: the bracket at every point",
    "laser_power_w": "Laser power while scanning, milliwatts (the plan file holds watts)",
    "gain": "Camera gain, a multiple of its base sensitivity",
    "dark_frames": "Laser-off frames per exposure (subtracted by process)",
    "trigger": "software: one move, one frame; hardware: the galvo plays each block as a waveform and "
    "triggers the camera (needs bracket = pass)",
    "retries": "Device timeouts retried before the scan pauses",
    "settle_timeout_s": "Timeout of a galvo move and settle, seconds",
    "grab_timeout_s": "Timeout of a camera frame, seconds",
}
_DEFAULTS = ScanPlan().to_dict()
_SOURCE = "scan plan"
_MORE = re.compile(r" \(and \d+ more\)$")


def tidy_message(message: str, source: str = _SOURCE) -> str:
    """``"SOURCE: (top level): exposures.0: reason (and N more)"`` as ``"exposures[0]: reason"``: the
    wording of ``ScanPlan.problems``, for a form that shows the other errors itself."""
    text = _MORE.sub("", message.removeprefix(f"{source}: ").removeprefix("(top level): "))
    location, sep, reason = text.partition(": ")
    return re.sub(r"\.(\d+)", r"[\1]", location) + sep + reason


def message_field(message: str) -> str | None:
    """The top-level plan field a tidied message starts with (``"region"`` for ``"region: ..."`` and
    ``"exposures"`` for ``"exposures[2]: ..."``), or None when it names none."""
    match = re.match(r"([a-z_]+)[.\[:]", message)
    return match.group(1) if match and match.group(1) in FIELDS else None


def flat_fields(data: dict[str, Any]) -> dict[str, Any]:
    """A plan's dict by dotted paths, one a form input: ``region.x_min``, ``block.0`` (exposures, a list
    of any length, stay one)."""
    out: dict[str, Any] = {}
    for name, value in data.items():
        if isinstance(value, dict):
            out.update({f"{name}.{key}": item for key, item in value.items()})
        elif isinstance(value, list) and name != "exposures":
            out.update({f"{name}.{k}": item for k, item in enumerate(value)})
        else:
            out[name] = value
    return out


def nested_fields(values: dict[str, Any]) -> dict[str, Any]:
    """The inverse of ``flat_fields`` (``block.0``, ``block.1`` in that order make the list)."""
    out: dict[str, Any] = {}
    for path, value in values.items():
        name, _, part = path.partition(".")
        if part.isdigit():
            out.setdefault(name, []).append(value)
        elif part:
            out.setdefault(name, {})[part] = value
        else:
            out[name] = value
    return out


def field_choices(name: str) -> tuple[str, ...]:
    """The values a ``Literal`` field takes (``"order"``: raster, serpentine); empty for any other."""
    annotation = ScanPlan.model_fields[name].annotation
    return get_args(annotation) if get_origin(annotation) is Literal else ()


def field_range(name: str) -> tuple[float | None, float | None]:
    """The model's bounds of a numeric field (``"rows"``, ``"region.x_min"``, ``"block"`` for each of its
    entries, or ``"block.0"``), ``(low, high)``, None where unbounded; an exclusive bound is given as
    the bound itself."""
    model: type[BaseModel] = ScanPlan
    name = re.sub(r"\.\d+$", "", name)
    if name.startswith("region."):
        model, name = Region, name.removeprefix("region.")
    info = model.model_fields[name]
    metadata = list(info.metadata)
    for element in get_args(info.annotation):  # tuple[Annotated[int, Field(...)], ...]
        metadata += [m for extra in get_args(element)[1:] for m in getattr(extra, "metadata", [])]
    low = high = None
    for bound in metadata:
        low = next((getattr(bound, a) for a in ("ge", "gt") if hasattr(bound, a)), low)
        high = next((getattr(bound, a) for a in ("le", "lt") if hasattr(bound, a)), high)
    return low, high


@dataclass(frozen=True)
class PlanCheck:
    """What ``check_plan`` found: ``plan``, the plan when every field is valid (limits aside, so that it can
    be estimated and saved), and the messages per field (``""`` for one that names no field), each message
    starting with its field. ``runnable``: the plan when nothing at all is wrong, else None."""

    plan: ScanPlan | None
    problems: dict[str, list[str]] = field(default_factory=dict)

    @property
    def runnable(self) -> ScanPlan | None:
        return None if self.problems else self.plan


def check_plan(
    data: dict[str, Any],
    *,
    unparsed: dict[str, str] | None = None,
    galvo: GalvoLimits | None = None,
    camera: CameraLimits | None = None,
    laser: LaserLimits | None = None,
) -> PlanCheck:
    """Validate ``data`` with ``plan_from_dict`` and the plan's ``problems`` against the limits, flagging
    every field at once; ``unparsed`` maps fields whose text did not parse to their message.

    ``plan_from_dict`` names only the first error. So the field it names (or an unparsed one) is put back
    to its default and the rest validated again, until the plan validates: a field is never repaired twice,
    so this ends. The defaults agree with any other value of the fields a cross-field check reads (one
    pass, software trigger, the widest region a 4096 grid needs), so a repair never invents an error
    elsewhere. The limits are then checked on the repaired plan, keeping only the fields the operator set.
    ``plan`` is None when anything was repaired.
    """
    found: dict[str, list[str]] = {name: [message] for name, message in (unparsed or {}).items()}
    trial = {**data, **{name: _DEFAULTS[name] for name in found}}
    while True:
        try:
            plan = plan_from_dict(trial, source=_SOURCE)
            break
        except InputError as exc:
            message = tidy_message(str(exc))
            name = message_field(message)
            if name is None or name in found:  # nothing left to repair: say it, offer no plan
                found.setdefault(name or "", []).append(message)
                return PlanCheck(None, found)
            found[name] = [message]
            trial[name] = _DEFAULTS[name]
    repaired = set(found)
    valid = None if repaired else plan
    for message in plan.problems(galvo=galvo, camera=camera, laser=laser):
        name = message_field(message) or ""
        if name not in repaired:  # a repaired field holds the default, not what the operator set
            found.setdefault(name, []).append(message)
    return PlanCheck(valid, found)


def plan_to_toml(plan: ScanPlan) -> str:
    """The plan as a TOML file that ``load_plan`` reads back to an equal plan (every field written)."""
    return "# dualstage scan plan (docs/operator-guide.md lists the fields)\n" + tomli_w.dumps(plan.to_dict())


def estimate_text(
    plan: ScanPlan | None,
    shape: tuple[int, int, int] | None,
    bytes_per_sample: int,
    frame_interval_s: float,
    target: Path | None,
) -> tuple[str, str | None]:
    """The estimate of ``plan`` on frames of ``shape`` (H, W, C), beside the free space at ``target``, and
    the target's problem when the raw frames will not fit there (else None)."""
    if plan is None:
        return "Estimate: fix the marked fields first", None
    if shape is None:
        return "Estimate: needs the camera's frame format (no camera yet)", None
    # The devices report no slew time: like the command line, the estimate is the exposures' own.
    estimate = plan.estimate(
        frame_shape=shape, bytes_per_sample=bytes_per_sample, frame_interval_s=frame_interval_s, move_s=0.0
    )
    text = estimate.describe()
    if target is None:
        return text, None
    where = nearest_existing(target)
    free = shutil.disk_usage(where).free
    text += f"; {format_bytes(free)} free at {where}"
    if estimate.raw_bytes <= free:
        return text, None
    return text + ": will not fit", (
        f"target: {format_bytes(estimate.raw_bytes)} of raw frames will not fit in the {format_bytes(free)} "
        f"free at {where}: choose a directory on a larger disk, or scan fewer points or exposures"
    )


_FIX_FILE = (
    "the editor keeps the plan it had; correct the file (docs/operator-guide.md lists the plan's fields) "
    "and load it again"
)


def read_plan_file(path: Path) -> ScanPlan:
    """``load_plan(path)``; any failure an ``InputError`` naming the file (and the field) and what to do."""
    try:
        return load_plan(path)
    except OSError as exc:
        raise InputError(f"{path}: cannot read it ({exc.strerror or exc}); {_FIX_FILE}") from None
    except InputError as exc:
        raise InputError(f"{exc}; {_FIX_FILE}") from None


def write_plan_file(path: Path, plan: ScanPlan) -> None:
    """``plan`` as TOML at ``path``; ``InputError`` naming the file when it cannot be written."""
    try:
        path.write_text(plan_to_toml(plan), "utf-8")
    except OSError as exc:
        raise InputError(f"{path}: cannot write it ({exc.strerror or exc}); choose another file") from None
