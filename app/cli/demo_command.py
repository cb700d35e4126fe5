"""``dualstage demo``: the headless demonstration that ``make run`` falls back to without a display."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``demo`` (filled in later in this change)."""
    parser = subparsers.add_parser("demo", help="headless demonstration: relight an analytic scene")
    parser.set_defaults(func=None)
