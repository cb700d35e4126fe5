"""``dualstage envmap``: convert environment maps between layouts and write the built-in ones.

``dualstage envmap convert IN OUT --to LAYOUT [--size N] [--from LAYOUT] [--rotate YAW,PITCH,ROLL]``
``dualstage envmap builtin NAME OUT [--size N]``
"""

from __future__ import annotations

import argparse
import math
import sys

from dualstage.processing import envmap
from dualstage.processing.errors import InputError
from dualstage.processing.rotation import euler_to_matrix


def parse_rotation(text: str) -> tuple[float, float, float]:
    """``"YAW,PITCH,ROLL"`` in degrees -> radians; one or two values leave the rest at 0."""
    parts = [p.strip() for p in text.split(",")]
    if not 1 <= len(parts) <= 3:
        raise InputError(f"--rotate: expected YAW,PITCH,ROLL in degrees, got {text!r}")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise InputError(f"--rotate: expected YAW,PITCH,ROLL in degrees, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise InputError(f"--rotate: angles must be finite, got {text!r}")
    values += [0.0] * (3 - len(values))
    return math.radians(values[0]), math.radians(values[1]), math.radians(values[2])


def _convert(args: argparse.Namespace) -> int:
    image, layout = envmap.load_envmap(args.input, layout=args.source_layout)
    rotation = euler_to_matrix(*parse_rotation(args.rotate)) if args.rotate else None
    out = envmap.resample(image, layout, args.to, size=args.size, rotation=rotation)
    envmap.write_envmap(args.output, out)
    src_size = f"{image.shape[1]} x {image.shape[0]}"
    print(f"{args.output}: {args.to} {out.shape[1]} x {out.shape[0]} from {layout} {src_size}")
    return 0


def _builtin(args: argparse.Namespace) -> int:
    spec = args.name if args.name.startswith(envmap.builtin.PREFIX) else envmap.builtin.PREFIX + args.name
    image, _ = envmap.load_envmap(spec, size=args.size)
    envmap.write_envmap(args.output, image)
    print(f"{args.output}: {spec} lat-long {image.shape[1]} x {image.shape[0]}")
    return 0


#: Largest --size accepted: a 16384-row lat-long map is 32768 x 16384 RGB, 6 GiB as float32.
MAX_SIZE = 16384


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if not 1 <= value <= MAX_SIZE:
        raise argparse.ArgumentTypeError(f"expected an integer from 1 to {MAX_SIZE}, got {text!r}")
    return value


def _no_subcommand(args: argparse.Namespace) -> int:
    args.envmap_parser.print_help(sys.stderr)
    return 2


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``envmap convert`` and ``envmap builtin``."""
    parser = subparsers.add_parser(
        "envmap",
        help="convert environment maps; write the built-in ones",
        description="Convert environment maps between layouts and write the built-in procedural maps. "
        "Layouts and conventions: docs/environment-maps.md.",
    )
    parser.set_defaults(func=_no_subcommand, envmap_parser=parser)
    sub = parser.add_subparsers(dest="envmap_command", metavar="ACTION")

    convert = sub.add_parser(
        "convert",
        help="resample a map into another layout (and rotate it)",
        description="Resample IN (.exr, .hdr, .png, .jpg or builtin:NAME) into layout --to and write OUT "
        "(.exr, .hdr, or .png as an 8-bit sRGB preview). Filtering keeps the energy of small bright lights.",
    )
    convert.add_argument("input", metavar="IN", help="input map: a file or builtin:NAME[?key=value&...]")
    convert.add_argument("output", metavar="OUT", help="output file (.exr, .hdr or .png)")
    convert.add_argument("--to", required=True, choices=envmap.LAYOUTS, help="output layout")
    convert.add_argument(
        "--from",
        dest="source_layout",
        choices=envmap.LAYOUTS,
        help="input layout; needed for square maps (angular or mirrorball), else inferred from the shape",
    )
    convert.add_argument(
        "--size",
        type=_positive_int,
        help="output resolution: lat-long height, angular/mirror-ball diameter, or cube face edge "
        "(default: about as many pixels as the input)",
    )
    convert.add_argument(
        "--rotate",
        metavar="YAW,PITCH,ROLL",
        help="rotate the environment by these angles in degrees (yaw about +z, pitch about +y, "
        "roll about +x), e.g. -90,0,0; missing values are 0",
    )
    convert.set_defaults(func=_convert)

    builtin = sub.add_parser(
        "builtin",
        help="write a built-in procedural map (lat-long)",
        description=f"Write a built-in map as a lat-long image. Names: {', '.join(envmap.builtin_names())}; "
        "parameters as NAME?key=value&key=value (see docs/environment-maps.md).",
    )
    builtin.add_argument("name", metavar="NAME", help="built-in map, e.g. sun-sky or 'directional?angle=5'")
    builtin.add_argument("output", metavar="OUT", help="output file (.exr, .hdr or .png)")
    builtin.add_argument(
        "--size", type=_positive_int, default=envmap.builtin.DEFAULT_SIZE, help="lat-long height in pixels"
    )
    builtin.set_defaults(func=_builtin)
