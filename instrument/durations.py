"""How long something takes, as an operator reads it at a glance: 7.5 s, 42 s, 12 min, 3.2 h."""

from __future__ import annotations

import math


def format_duration(seconds: float) -> str:
    """``seconds`` (>= 0; negative counts as 0) in the unit that keeps it short: two significant digits
    below 10 s, whole seconds below 2 min, whole minutes below 2 h, then hours to a tenth."""
    if not math.isfinite(seconds):
        return "-"
    seconds = max(0.0, seconds)
    if seconds < 10:
        return f"{seconds:.2g} s"
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
