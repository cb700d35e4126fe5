"""``dualstage plugins``: the installed plugins and whether each loaded, with the reason when not.

``dualstage plugins [--json] [--verbose]``

Every entry point of the group ``dualstage.plugins`` is listed, ours and third parties' alike, with its kind,
version, the distribution that provides it, and for one that did not load the one-line reason. A listing is
not an error: the exit status is 0 even when some plugin failed to load.
"""

from __future__ import annotations

import argparse
import json
import textwrap
from typing import Any

from dualstage.instrument.plugin import ENTRY_POINT_GROUP
from dualstage.instrument.registry import PluginInfo, discover

COLUMNS = ("NAME", "KIND", "VERSION", "STATUS", "DISTRIBUTION", "SUMMARY / REASON")


def plugin_record(info: PluginInfo) -> dict[str, Any]:
    """One plugin as JSON-compatible data: what ``--json`` prints for each."""
    return {
        "name": info.name,
        "kind": info.kind.value if info.kind is not None else None,
        "version": info.version,
        "loaded": info.loaded,
        "error": info.error,
        "distribution": info.distribution,
        "target": info.target,
        "summary": info.summary,
        "options": dict(info.spec.options) if info.spec is not None else {},
        "traceback": info.details,
    }


def _row(record: dict[str, Any]) -> tuple[str, ...]:
    return (
        record["name"],
        record["kind"] or "-",
        record["version"] or "-",
        "loaded" if record["loaded"] else "FAILED",
        record["distribution"] or "-",
        record["summary"] if record["loaded"] else record["error"],
    )


def _details(record: dict[str, Any]) -> list[str]:
    """What ``--verbose`` adds under a plugin's row: its entry point, options and traceback."""
    lines = [f"    entry point: {record['target']}"]
    if record["options"]:
        width = max(map(len, record["options"]))
        lines.append("    options:")
        lines += [f"      {key:<{width}}  {text}" for key, text in record["options"].items()]
    elif record["loaded"]:
        lines.append("    options: none")
    if record["traceback"]:
        lines.append("    traceback:")
        lines.append(textwrap.indent(record["traceback"].rstrip("\n"), "      "))
    return lines


def format_table(records: list[dict[str, Any]], *, verbose: bool = False) -> str:
    """The listing a person reads: one aligned row per plugin and a closing count."""
    if not records:
        return f"no plugins installed (entry-point group {ENTRY_POINT_GROUP})"
    rows = [COLUMNS, *map(_row, records)]
    widths = [max(len(row[i]) for row in rows) for i in range(len(COLUMNS) - 1)]
    lines = []
    for index, row in enumerate(rows):
        lines.append("  ".join(f"{cell:<{w}}" for cell, w in zip(row, widths, strict=False)) + "  " + row[-1])
        if verbose and index > 0:
            lines += _details(records[index - 1])
    failed = sum(not r["loaded"] for r in records)
    summary = f"{len(records)} plugins: {len(records) - failed} loaded, {failed} failed"
    if failed and not verbose:
        summary += " (--verbose shows the tracebacks)"
    return "\n".join([*lines, "", summary])


def run(args: argparse.Namespace) -> int:
    records = [plugin_record(info) for info in discover()]
    if args.json:
        print(json.dumps(records, indent=2))
    else:
        print(format_table(records, verbose=args.verbose))
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``plugins`` command."""
    parser = subparsers.add_parser(
        "plugins",
        help="installed plugins and whether each loaded, with the reason when not",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Writing a plugin: docs/plugins.md.",
    )
    parser.add_argument(
        "--json",
        action="store_true",
        help="print a JSON list, one object per plugin (name, kind, version, loaded, error, distribution, "
        "target, summary, options, traceback)",
    )
    parser.add_argument(
        "--verbose",
        "-v",
        action="store_true",
        help="show each plugin's entry point and options, and the traceback of failed ones",
    )
    parser.set_defaults(func=run)
