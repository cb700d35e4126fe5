"""One small thread pool for the simulator's array work: numpy releases the GIL inside its loops, so two
threads over two halves of an image use both cores of the machines this runs on."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

#: How many parts a frame's pixels are split into.
PARTS = 2
_POOL: ThreadPoolExecutor | None = None


def pool() -> ThreadPoolExecutor:
    """The process's pool of ``PARTS`` worker threads, made on first use."""
    global _POOL  # noqa: PLW0603 - one pool per process
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max_workers=PARTS, thread_name_prefix="virtual-stage")
    return _POOL
