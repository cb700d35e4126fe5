"""``dualstage envmap``: convert environment maps between layouts and write the built-in ones."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``envmap convert`` and ``envmap builtin`` (filled in by the environment-map work)."""
    parser = subparsers.add_parser("envmap", help="convert environment maps; write the built-in ones")
    parser.set_defaults(func=None)
