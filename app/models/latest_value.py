"""A one-slot hand-off between a producer thread and the display: the newest value wins.

The scan thread puts every frame; the GUI takes at its display rate and never sees a backlog. Only the
display drops frames this way: storage has its own path (the runner writes every frame to the dataset).
"""

from __future__ import annotations

import threading
from typing import Generic, TypeVar

T = TypeVar("T")


class LatestValue(Generic[T]):
    """``put`` from any thread overwrites; ``take`` gives the newest value once, then None until the next."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._value: T | None = None
        self._fresh = False
        self.put_count = 0
        self.taken_count = 0

    def put(self, value: T) -> None:
        with self._lock:
            self._value = value
            self._fresh = True
            self.put_count += 1

    def take(self) -> T | None:
        """The value put since the last ``take``, or None (nothing new)."""
        with self._lock:
            if not self._fresh:
                return None
            self._fresh = False
            self.taken_count += 1
            return self._value

    @property
    def pending(self) -> bool:
        """Whether a value is waiting to be taken."""
        with self._lock:
            return self._fresh

    @property
    def skipped(self) -> int:
        """Values overwritten before anyone took them (display drops, not storage drops)."""
        with self._lock:
            return self.put_count - self.taken_count - (1 if self._fresh else 0)
