"""dualstage gui: the desktop application (also what `dualstage` with no command opens).

    dualstage gui [--settings FILE] [--check] [--relight DATASET]

It starts on the virtual stage unless the Instrument panel (remembered in the settings) names other
plugins. ``--relight DATASET`` opens only the real-time relighting window on a processed dataset, no
instrument (File > Relight a dataset in the main window opens the same window beside it). Qt is imported
only here, so every other command runs where no display libraries exist.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``gui`` command."""
    parser = subparsers.add_parser(
        "gui",
        help="the desktop application (the default command)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--settings", type=Path, help="settings file (default: ~/.config/dualstage/dualstage.ini)"
    )
    parser.add_argument(
        "--check", action="store_true", help="check that the application can start here, then exit"
    )
    parser.add_argument(
        "--relight",
        type=Path,
        metavar="DATASET",
        help="open only the relighting window on this processed dataset",
    )
    parser.set_defaults(func=run)


def has_display() -> bool:
    """Whether a window can open: an X or Wayland display, or a Qt platform chosen explicitly."""
    if sys.platform in ("win32", "darwin"):
        return True
    return bool(
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or os.environ.get("QT_QPA_PLATFORM")
    )


def run(args: argparse.Namespace) -> int:
    if not has_display():
        raise ValueError(
            "no display: the desktop application needs X11 or Wayland (set DISPLAY, or run it under "
            "xvfb-run); every headless step is a command: dualstage --help"
        )
    try:
        from dualstage.app.qt import application  # noqa: PLC0415 - Qt is loaded only for the GUI
    except ImportError as exc:
        raise ValueError(f"the desktop application cannot start: {exc}") from None
    if args.check:
        application.application()
        print("dualstage gui: ready", file=sys.stderr)
        return 0
    if args.relight is not None and not args.relight.is_dir():
        raise ValueError(f"--relight {args.relight}: no such dataset directory")
    return application.run(args.settings, relight=args.relight)
