"""The command-line options that choose an instrument plugin and set its options (scan, calibrate)."""

from __future__ import annotations

import argparse
import json
from typing import Any


def add_instrument_arguments(parser: argparse.ArgumentParser) -> None:
    """``--instrument``, ``--scene``, ``--seed`` and ``--option KEY=VALUE``."""
    parser.add_argument(
        "--instrument", default="virtual-stage", help="instrument plugin (default virtual-stage)"
    )
    parser.add_argument("--scene", help="virtual stage: the scene")
    parser.add_argument("--seed", type=int, help="virtual stage: the noise seed")
    parser.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="instrument plugin option (repeatable); VALUE is parsed as JSON when it can be",
    )


def instrument_options(args: argparse.Namespace) -> dict[str, Any]:
    """The plugin options the arguments give; ``ValueError`` for a malformed ``--option``."""
    options: dict[str, Any] = {}
    for item in args.option:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--option: expected KEY=VALUE, got {item!r}")
        try:
            options[key] = json.loads(value)
        except json.JSONDecodeError as exc:
            if value.lstrip().startswith(("{", "[")):  # meant as JSON: a plain word is a string value
                reason = f"{exc.msg} at character {exc.pos}"
                raise ValueError(f"--option {key}: not valid JSON ({reason})") from None
            options[key] = value
    if args.scene is not None:
        options["scene"] = args.scene
    if args.seed is not None:
        options["seed"] = args.seed
    return options
