"""Times and powers as an operator reads them: one prefix picked by magnitude, a few significant digits.

``format_seconds(2e-4)`` is ``"200 µs"``, never ``"0.0002 ms"``; ``format_duration`` is for spans that may
last hours (an ETA); ``format_watts`` for laser powers. Values are SI (seconds, watts) everywhere in the
code; only this text carries a prefix. Text an operator edits and that must read back exactly is
``plan_text.format_seconds``'s.
"""

from __future__ import annotations

import math

MICRO = "\u00b5"  # MICRO SIGN, as parse_seconds reads it
_PREFIXES = (("", 0), ("m", -3), (MICRO, -6), ("n", -9))
DIGITS = 3  # significant digits shown unless asked otherwise


def _positional(value: float, digits: int) -> str:
    """``value`` >= 0 rounded to ``digits`` significant digits, without an exponent or trailing zeros."""
    if value == 0:
        return "0"
    decimals = max(digits - 1 - math.floor(math.log10(value)), 0)
    text = f"{value:.{decimals}f}"
    return text.rstrip("0").rstrip(".") if "." in text else text


def format_si(value: float, unit: str, *, digits: int = DIGITS) -> str:
    """``value`` (in ``unit``) with the prefix among none, m, µ, n that keeps the number in [1, 1000):
    ``format_si(2.5e-3, "W")`` -> ``"2.5 mW"``; below a nano-unit it stays in n, at or above one unit
    in the unit itself (``"1234 s"``, no exponent); non-finite values as Python writes them."""
    if not math.isfinite(value):
        return f"{value} {unit}"
    size = abs(value)
    if size == 0:
        return f"0 {unit}"
    rounded = float(
        f"{size:.{digits - 1}e}"
    )  # the prefix of the rounded number: 999.96e-6 is 1 m, not 1000 µ
    prefix, power = next(((p, k) for p, k in _PREFIXES if rounded >= 10.0**k), _PREFIXES[-1])
    return f"{'-' if value < 0 else ''}{_positional(size / 10.0**power, digits)} {prefix}{unit}"


def format_seconds(seconds: float, *, digits: int = DIGITS) -> str:
    """A time in s, ms, µs or ns by magnitude: ``2e-4`` -> ``"200 µs"``, ``0.0042`` -> ``"4.2 ms"``,
    ``1.5`` -> ``"1.5 s"``, ``3.25e-8`` -> ``"32.5 ns"``; ``digits`` significant digits (trailing zeros
    dropped)."""
    return format_si(seconds, "s", digits=digits)


def format_duration(seconds: float, *, digits: int = 2) -> str:
    """A span that may be long: below 90 s as ``format_seconds`` (``"45 s"``, ``"12 ms"``), then in whole
    minutes (``"47 min"``) below 90 minutes, then in hours (``"1.5 h"``, ``"40 h"``)."""
    if not math.isfinite(seconds):
        return f"{seconds} s"
    size = abs(seconds)
    sign = "-" if seconds < 0 else ""
    if size < 89.5:
        return format_seconds(seconds, digits=max(digits, 2))
    if size < 5370:
        return f"{sign}{size / 60:.0f} min"
    hours = size / 3600
    return f"{sign}{hours:.1f} h" if hours < 10 else f"{sign}{hours:.0f} h"


def format_watts(watts: float, *, digits: int = DIGITS) -> str:
    """A power in W, mW, µW or nW by magnitude: ``2.5e-3`` -> ``"2.5 mW"``."""
    return format_si(watts, "W", digits=digits)
