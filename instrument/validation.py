"""One way to say what is wrong with a validated file: the file (or source), the dotted field, the reason."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError

from dualstage.processing.errors import InputError

M = TypeVar("M", bound=BaseModel)


def describe_validation_error(error: ValidationError, source: str, *, unknown: str = "unknown field") -> str:
    """``"SOURCE: a.b.c: reason (and N more)"`` for the first of pydantic's errors.

    ``unknown`` replaces pydantic's wording for a key the model does not have (say where the keys are).
    """
    first = error.errors()[0]
    location = ".".join(str(part) for part in first["loc"]) or "(top level)"
    message = first["msg"].removeprefix("Value error, ")
    if first["type"] == "extra_forbidden":
        message = unknown
    elif first["type"] == "missing":
        message = "missing"
    elif first["type"] in ("tuple_type", "list_type"):
        # Most often one value where a list goes: show it as a one-item list (TOML and JSON write it alike).
        given = first.get("input")
        example = json.dumps([given]) if isinstance(given, str | int | float) else "[...]"
        message = f"expected a list, e.g. {example}"
    elif isinstance(first.get("input"), str | int | float) and not isinstance(first.get("input"), bool):
        message = f"{message} (got {first['input']!r})"  # the operator sees what was read
    more = f" (and {error.error_count() - 1} more)" if error.error_count() > 1 else ""
    return f"{source}: {location}: {message}{more}"


def read_settings(path: Path) -> dict[str, Any]:
    """The mapping in a TOML file (or JSON for a ``.json`` suffix); ``InputError`` naming the file when it
    does not parse. ``OSError`` (missing, unreadable) passes through with the path in it."""
    text = path.read_text("utf-8")
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        kind = "JSON" if path.suffix.lower() == ".json" else "TOML"
        raise InputError(f"{path}: not valid {kind}: {exc}") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected a mapping of fields at the top level")
    return data


def validated(model: type[M], data: Any, source: str, *, unknown: str = "unknown field") -> M:
    """``model`` validated from ``data``; ``InputError`` from ``describe_validation_error``."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise InputError(describe_validation_error(exc, source, unknown=unknown)) from None
