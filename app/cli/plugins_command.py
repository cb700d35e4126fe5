"""``dualstage plugins``: the installed plugins and whether each loaded, with the reason when not.

``dualstage plugins [--json] [--verbose]``

Every entry point of the group ``dualstage.plugins`` is listed, ours and third parties' alike, with its kind,
version, the distribution that provides it, and for one that did not load the one-line reason; ``--verbose``
adds each option with its default and the values it allows, where the plugin declares them. A listing is
not an error: the exit status is 0 even when some plugin failed to load.
"""

from __future__ import annotations

import argparse
import json
import textwrap
from typing import Any

from dualstage.instrument.plugin import ENTRY_POINT_GROUP, OptionSpec, option_specs
from dualstage.instrument.registry import PluginInfo, discover

COLUMNS = ("NAME", "KIND", "VERSION", "STATUS", "DISTRIBUTION", "SUMMARY / REASON")


def option_record(spec: OptionSpec) -> dict[str, Any]:
    """One option as JSON-compatible data: its description, default (null: none) and choices."""
    return {"description": spec.description, "default": spec.default, "choices": list(spec.choices)}


def option_text(spec: OptionSpec) -> str:
    """An option's line in the listing: ``"line speed, baud (default 115200)"``,
    ``"the object in the sphere (default glossy-sphere; one of empty, ...)"``."""
    said = [f"default {json_text(spec.default)}"] if spec.default is not None else []
    if spec.choices:
        said.append("one of " + ", ".join(map(json_text, spec.choices)))
    return spec.description + (f" ({'; '.join(said)})" if said else "")


def json_text(value: Any) -> str:
    """A value as ``--option key=value`` takes it: text as it is, anything else as JSON (``true``, ``0``)."""
    return value if isinstance(value, str) else json.dumps(value)


def plugin_record(info: PluginInfo) -> dict[str, Any]:
    """One plugin as JSON-compatible data: what ``--json`` prints for each (``options``: the description of
    each option; ``option_specs``: also its default and choices)."""
    specs = option_specs(info.spec.options) if info.spec is not None else {}
    return {
        "name": info.name,
        "kind": info.kind.value if info.kind is not None else None,
        "version": info.version,
        "loaded": info.loaded,
        "error": info.error,
        "distribution": info.distribution,
        "target": info.target,
        "summary": info.summary,
        "options": {name: spec.description for name, spec in specs.items()},
        "option_specs": {name: option_record(spec) for name, spec in specs.items()},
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
        lines += [
            f"      {key:<{width}}  {option_text(OptionSpec(**spec))}"
            for key, spec in record["option_specs"].items()
        ]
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
        "target, summary, options, option_specs, traceback)",
    )
    parser.add_argument(
        "--verbose",
        "-v",
        action="store_true",
        help="show each plugin's entry point and options (with their defaults and choices), and the "
        "traceback of failed ones",
    )
    parser.set_defaults(func=run)
