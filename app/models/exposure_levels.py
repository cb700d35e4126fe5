"""The fisheye monitor's display levels, one pair per exposure time (Qt-free).

An HDR bracket taken pass by pass changes the exposure by up to three decades between passes: one pair of
levels makes the short passes black and the long ones clipped. The monitor keeps the levels of each
exposure: its auto levels when a frame of a new exposure arrives, or the operator's when they set them
while that exposure was shown; a frame of an exposure seen before gets that exposure's levels back.
"""

from __future__ import annotations

#: Exposures within this relative difference are the same (a camera rounds the time it is given).
SAME_EXPOSURE = 1e-3

Levels = tuple[float, float]


def same_exposure(a_s: float, b_s: float) -> bool:
    """Whether exposure times ``a_s`` and ``b_s`` (s) are the same one (``SAME_EXPOSURE``)."""
    return abs(a_s - b_s) <= SAME_EXPOSURE * max(abs(a_s), abs(b_s))


class ExposureLevels:
    """Display levels ``(low, high)`` (the display's units: DN, or log10 DN) by exposure time in s."""

    def __init__(self) -> None:
        self._levels: list[tuple[float, Levels]] = []

    def levels_for(self, exposure_s: float) -> Levels | None:
        """The levels kept for ``exposure_s``, None when none are (the caller takes auto levels)."""
        return next((levels for e, levels in self._levels if same_exposure(e, exposure_s)), None)

    def keep(self, exposure_s: float, levels: Levels) -> None:
        """Keep ``levels`` for ``exposure_s`` (replacing what was kept for it)."""
        self._levels = [(e, kept) for e, kept in self._levels if not same_exposure(e, exposure_s)]
        self._levels.append((float(exposure_s), (float(levels[0]), float(levels[1]))))

    def forget(self) -> None:
        """Keep nothing (a new scale or colour mode, whose units differ; the auto levels button)."""
        self._levels = []
