"""The ``dualstage`` command: parses arguments, runs one command, turns bad input into one line on stderr.

Each command lives in its own module with ``register(subparsers)``, which adds its parser and sets
``func`` (a callable taking the parsed ``argparse.Namespace`` and returning an exit status); ``COMMANDS``
names them. Only commands that are built are listed: the list in ``--help`` is what works. ``dualstage
COMMAND ...`` imports that command's module alone, so that it starts without the others' dependencies.

Exit status: 0 done; 2 bad input (a usage error, an unreadable or invalid file or field, a plugin that is
not installed, did not load or is of the wrong kind); 3 a device failed (``instrument.errors.DeviceError``:
timeout, disconnected, refused, out of limits); 130 interrupted. Errors are one line on stderr, no traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import re
import signal
import sys
import threading
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from importlib import import_module
from importlib.metadata import PackageNotFoundError, version
from typing import Any, NoReturn, cast

from dualstage.instrument.errors import DeviceError
from dualstage.instrument.registry import PluginError


@dataclass(frozen=True)
class Command:
    """A sub-command: its name on the command line and its module here, which has ``register(subparsers)``."""

    name: str
    module: str

    def register(self, subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
        # Imported only when registered: a command's dependencies (scipy, zarr, moderngl, ...) cost up to a
        # second or two to import, and one command needs only its own.
        import_module(f"{__package__}.{self.module}").register(subparsers)


COMMANDS = tuple(
    Command(name, f"{name}_command")
    for name in (
        "envmap",
        "demo",
        "plugins",
        "bench",
        "scan",
        "process",
        "render",
        "truth",
        "calibrate",
        "info",
        "verify",
        "gui",
    )
)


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
        for text in ("description", "epilog"):  # commands' docstrings, whose ``code`` marks read as noise
            if isinstance(kwargs.get(text), str):
                kwargs[text] = kwargs[text].replace("``", "")
        super().__init__(*args, **kwargs)
        # "-90,0,0" (a negative yaw) and "-5x3" (a grid, refused by its own check with a reason) are values,
        # not options: argparse's own rule only knows plain numbers.
        self._negative_number_matcher = re.compile(r"^-\d[\d.,eExX+-]*$")

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser, one sub-command per entry of ``COMMANDS``.

    With ``command`` (a name in ``COMMANDS``), only that command is registered, so only its module is
    imported; otherwise (or if no entry has that name) all of them, as ``--help`` lists them.
    """
    parser = OneLineErrorParser(
        prog="dualstage",
        description="Run a dual light stage and relight what it captures.",
        epilog="Every command has --help. Conventions and file layouts: docs/ in the source tree.",
    )
    parser.add_argument("--version", action="version", version=f"dualstage {_version()}")
    # Each sub-parser is a OneLineErrorParser; the commands take them as ArgumentParsers (typeshed makes
    # _SubParsersAction invariant, though a command only calls add_parser on it).
    subparsers = cast(
        "argparse._SubParsersAction[argparse.ArgumentParser]",
        parser.add_subparsers(dest="command", metavar="COMMAND"),
    )
    chosen = [entry for entry in COMMANDS if command is not None and getattr(entry, "name", None) == command]
    for entry in chosen or COMMANDS:
        entry.register(subparsers)
    return parser


def _innermost(parser: argparse.ArgumentParser, args: argparse.Namespace) -> argparse.ArgumentParser:
    """The innermost sub-command parser that ``args`` went through, e.g. ``dualstage envmap builtin``'s."""
    while True:
        chosen = None
        for action in parser._actions:  # argparse has no public way to reach its sub-parsers
            if isinstance(action, argparse._SubParsersAction):
                chosen = action.choices.get(getattr(args, action.dest, None) or "")
        if chosen is None:
            return parser
        parser = chosen


def _command_named(argv: Sequence[str]) -> str | None:
    """The command in ``argv`` if it starts with one (no top-level option before it), else None."""
    return argv[0] if argv and not argv[0].startswith("-") else None


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


@contextlib.contextmanager
def _sigterm_interrupts(command: str | None) -> Iterator[None]:
    """While a headless command runs, SIGTERM (``kill``, a system shutting down) stops it as Ctrl-C does.

    By default SIGTERM ends Python at once: a scan would die without switching the laser off, and with no
    word in its journal.
    Not for the desktop application (Qt's loop owns it), nor off the main thread (where Python cannot set
    a handler); the previous handler is put back afterwards (``main`` may be called in-process).
    """
    if command == "gui" or threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (also used as the console-script entry point)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_command_named(argv))
    args, unknown = parser.parse_known_args(argv)
    if unknown:
        # argparse blames the top-level parser; the command the user typed is the one to name and to ask
        # for --help.
        _innermost(parser, args).error(f"unrecognized arguments: {' '.join(unknown)}")
    if getattr(args, "func", None) is None:
        # No command: the desktop application, where a window can open; elsewhere the list of commands.
        # (already imported: with no command, every command was registered)
        if not import_module(f"{__package__}.gui_command").has_display():
            parser.print_help()
            print(
                "\ndualstage: no display, so the desktop application cannot open here; "
                "the commands above run headless.",
                file=sys.stderr,
            )
            return 0
        args = parser.parse_args(["gui"])
    try:
        with _sigterm_interrupts(args.command):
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
