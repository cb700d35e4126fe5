"""Where ``process``'s time goes: the seconds each block task spends in each stage of the chain.

A block task (``field_kernel.process_block``) starts a ``StageClock``, calls ``lap(stage)`` as each stage
of each scan pixel ends, and returns the seconds with its summary; ``process_dataset`` sums them over the
blocks it processed (task seconds: on two threads or workers they add up to about twice the wall time).
A lap costs one ``time.perf_counter`` call (well under a microsecond against milliseconds a stage).
"""

from __future__ import annotations

import time

#: The stages, in the chain's order: reading and decompressing the block's raw frames and exposures; the
#: HDR merge (dark correction fused in); the bounce light (flat field and ``L_avg``); the fisheye-to-field
#: mapping (``R = (L - rho L_avg) / k`` on the stored texels); writing the block's field chunks.
STAGES = ("read", "merge", "bounce_light", "map", "write")


class StageClock:
    """Seconds spent in each of ``STAGES`` since ``start`` (one block task's; not shared between threads)."""

    def __init__(self) -> None:
        self.seconds = dict.fromkeys(STAGES, 0.0)
        self._last = time.perf_counter()

    def start(self) -> None:
        """Begin timing the next stage now (time before this is counted in no stage)."""
        self._last = time.perf_counter()

    def lap(self, stage: str) -> None:
        """The time since the last lap (or ``start``) was spent in ``stage``."""
        now = time.perf_counter()
        self.seconds[stage] += now - self._last
        self._last = now
