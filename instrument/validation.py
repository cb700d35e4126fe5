"""One way to say what is wrong with a validated file: the file (or source), the dotted field, the reason."""

from __future__ import annotations

from pydantic import ValidationError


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
    more = f" (and {error.error_count() - 1} more)" if error.error_count() > 1 else ""
    return f"{source}: {location}: {message}{more}"
