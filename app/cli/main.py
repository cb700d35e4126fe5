"""The ``dualstage`` command: parses arguments, runs one command, turns bad input into one line on stderr.

Each command lives in its own module with ``register(subparsers)``, which adds its parser and sets
``func`` (a callable taking the parsed ``argparse.Namespace`` and returning an exit status).
Only commands that are built are registered: the list in ``--help`` is what works.

Exit status: 0 done; 2 bad input (a usage error, an unreadable or invalid file or field, a plugin that is
not installed, did not load or is of the wrong kind); 3 a device failed (``instrument.errors.DeviceError``:
timeout, disconnected, refused, out of limits); 130 interrupted. Errors are one line on stderr, no traceback.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence
from importlib.metadata import PackageNotFoundError, version
from typing import Any, NoReturn

from dualstage.instrument.errors import DeviceError
from dualstage.instrument.registry import PluginError

from . import (
    bench_command,
    calibrate_command,
    demo_command,
    envmap_command,
    gui_command,
    info_command,
    plugins_command,
    process_command,
    render_command,
    scan_command,
    truth_command,
)

COMMANDS = (
    envmap_command, demo_command, plugins_command, bench_command,
    scan_command, process_command, render_command, truth_command, calibrate_command, info_command,
    gui_command,
)  # fmt: skip

#: Exit status for bad input (file unreadable, field invalid): the message says which and why.
EXIT_BAD_INPUT = 2

#: Exit status for a device that failed (timeout, disconnected, refused, out of limits): the message names it.
EXIT_DEVICE = 3


def _version() -> str:
    try:
        return version("dualstage")
    except PackageNotFoundError:  # running from a source tree that was never installed
        return "unknown"


class OneLineErrorParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line on stderr (exit 2), not a usage block.

    Sub-parsers inherit the class, so every command behaves the same; ``--help`` still shows the usage.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        # "-90,0,0" (a negative yaw) is a value, not an option: argparse's own rule only knows plain numbers.
        self._negative_number_matcher = re.compile(r"^-\d[\d.,eE+-]*$")

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser, one sub-command per module in ``COMMANDS``."""
    parser = OneLineErrorParser(
        prog="dualstage",
        description="Run a dual light stage and relight what it captures.",
        epilog="Every command has --help. Conventions and file layouts: docs/ in the source tree.",
    )
    parser.add_argument("--version", action="version", version=f"dualstage {_version()}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMANDS:
        module.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (also used as the console-script entry point)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        # No command: the desktop application, where a window can open; elsewhere the list of commands.
        if not gui_command.has_display():
            parser.print_help()
            print("\ndualstage: no display, so the desktop application cannot open here; "
                  "the commands above run headless.", file=sys.stderr)  # fmt: skip
            return 0
        args = parser.parse_args(["gui"])
    try:
        return int(args.func(args) or 0)
    except DeviceError as exc:
        # The message names the device, the operation and what went wrong (instrument.errors).
        print(f"dualstage {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_DEVICE
    except (ValueError, OSError, MemoryError, PluginError) as exc:
        # Bad input or an unreadable/unwritable file: one line, no traceback. The messages name the file
        # or field (processing.errors.InputError) or the plugin; OSError carries the path in its filename.
        if isinstance(exc, MemoryError):
            message = "not enough memory for this size; choose a smaller --size"
        elif isinstance(exc, OSError) and exc.filename and exc.strerror:
            message = f"{exc.filename}: {exc.strerror}"
        else:
            message = str(exc) or type(exc).__name__
        print(f"dualstage {args.command}: error: {message}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"dualstage {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
