"""The Dask graph of ``process`` and where it runs: threads here, or a ``dask.distributed`` cluster.

``block_graph`` reads ``raw/frames`` and ``telemetry/exposure`` with ``dask.array.from_zarr`` in chunks of
every exposure of one block of scan pixels, ``(E, br, bc, H, W, 3)`` (one task reads the E storage chunks
of a block: no rechunk tasks, and on a cluster no frames travel between workers), and maps
:func:`.field_kernel.process_block` over the blocks with ``blockwise``; the mean dark frame of each
exposure, where the dataset has dark frames, is one more (small) input every block task shares. Each task
stores its own block of ``field/`` and returns the per-pixel summary, so the result is small. ``Scheduler``
computes it, here or on a cluster, and reports finished blocks.

Dask's array and distributed functions carry no type annotations; this module calls them through ``Any``
so that mypy stays strict for the rest of the package.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable
from typing import Any

import dask.array
import numpy as np
from dask.base import tokenize
from dask.callbacks import Callback

from dualstage.processing.errors import InputError

from .dataset import Dataset
from .field_kernel import SUMMARY, FieldRecipe, FieldTarget, process_block

Progress = Callable[[int, int], None]
Summary = np.ndarray[Any, np.dtype[np.float64]]

da: Any = dask.array

#: glibc tuning dask.distributed sets for its workers by default: it fixes the mmap threshold at 128 KiB,
#: so every frame-sized temporary of the HDR merge is mapped and faulted in afresh (docs/processing.md).
TRIM_VARIABLE = "MALLOC_TRIM_THRESHOLD_"

#: Scheduler names run on this machine; anything else must be a distributed address (``tcp://...``).
LOCAL_SCHEDULERS = {None: "threads", "threads": "threads", "sync": "synchronous"}


def block_graph(dataset: Dataset, recipe: FieldRecipe, target: FieldTarget) -> Any:
    """The Dask array ``(R, C, len(SUMMARY))`` whose block tasks process and store the field."""
    layout = dataset.layout
    e = int(layout.exposures)
    br, bc = (int(b) for b in layout.block)
    frames = da.from_zarr(dataset.frames, chunks=(e, br, bc, layout.height, layout.width, 3))
    exposure = da.from_zarr(dataset.telemetry("exposure"), chunks=(e, br, bc))
    index = da.from_array(
        np.arange(layout.rows * layout.cols, dtype=np.int64).reshape(layout.rows, layout.cols),
        chunks=(br, bc),
    )
    if dataset.dark is not None:
        dark_args: tuple[Any, ...] = (da.from_zarr(dataset.dark).astype(np.float32).mean(axis=1), "ehwc")
    else:
        dark_args = (None, None)
    return da.blockwise(
        process_block,
        "ijs",
        frames,
        "eijhwc",
        exposure,
        "eij",
        *dark_args,
        index,
        "ij",
        new_axes={"s": len(SUMMARY)},
        concatenate=True,
        dtype=np.float64,
        meta=np.empty((0, 0, 0)),
        recipe=recipe,
        target=target,
        cols=int(layout.cols),
        name="process-block-" + tokenize(target, recipe, str(dataset.path)),
    )


class _BlockCounter(Callback):
    """Reports the finished block tasks of a local scheduler."""

    def __init__(self, name: str, total: int, progress: Progress) -> None:
        super().__init__()  # type: ignore[no-untyped-call]
        self._name, self._total, self._progress, self._done = name, total, progress, 0

    def _posttask(self, key: Any, result: Any, dsk: Any, state: Any, worker_id: Any) -> None:
        if isinstance(key, tuple) and key and key[0] == self._name:
            self._done += 1
            self._progress(self._done, self._total)


class Scheduler:
    """Where a graph runs: ``None`` or ``"threads"`` (Dask's threaded scheduler), ``"sync"`` (one thread),
    or a ``dask.distributed`` scheduler address, connected to on entering (``with Scheduler(...)``)."""

    def __init__(self, scheduler: str | None) -> None:
        if scheduler not in LOCAL_SCHEDULERS and "://" not in str(scheduler):
            raise InputError(
                f"scheduler: expected threads, sync or a dask.distributed address such as tcp://host:8786, "
                f"got {scheduler!r}"
            )
        self.name = LOCAL_SCHEDULERS.get(scheduler, str(scheduler))
        self._client: Any = None
        #: What the user should know about the workers (one line each), found on connecting.
        self.notes: list[str] = []

    @property
    def local(self) -> bool:
        return "://" not in self.name

    def __enter__(self) -> Scheduler:
        if not self.local:
            cluster: Any = importlib.import_module("distributed")  # 0.4 s to load: only for a cluster
            try:
                self._client = cluster.Client(self.name, timeout="10s", set_as_default=False)
            except (OSError, TimeoutError) as exc:
                raise InputError(f"scheduler {self.name}: cannot connect ({exc})") from None
            trims = self._client.run(os.environ.get, TRIM_VARIABLE)
            if any(value is not None for value in trims.values()):
                self.notes.append(
                    f"the workers run with {TRIM_VARIABLE} set (dask's default), which makes processing "
                    "4-5 times slower; see docs/processing.md, 'On a cluster'"
                )
        return self

    def __exit__(self, *exc: object) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def compute(self, graph: Any, progress: Progress | None) -> Summary:
        """``block_graph``'s array, reporting ``progress(done, total)`` in blocks as they finish."""
        if self.local:
            if progress is None:
                return np.asarray(graph.compute(scheduler=self.name))
            total = int(np.prod(graph.numblocks))
            progress(0, total)  # the bar shows its total from the start, not after the first block
            with _BlockCounter(graph.name, total, progress):
                return np.asarray(graph.compute(scheduler=self.name))
        if self._client is None:
            raise RuntimeError("Scheduler.compute: enter the scheduler (with Scheduler(...)) first")
        return _on_cluster(self._client, graph, progress)


def _on_cluster(client: Any, graph: Any, progress: Progress | None) -> Summary:
    cluster: Any = importlib.import_module("distributed")
    blocks = graph.to_delayed().ravel().tolist()
    futures = client.compute(blocks)
    if progress is not None:
        progress(0, len(futures))
    position = {future.key: k for k, future in enumerate(futures)}
    results: list[Any] = [None] * len(futures)
    for done, future in enumerate(cluster.as_completed(futures, loop=client.loop), start=1):
        results[position[future.key]] = future.result()
        if progress is not None:
            progress(done, len(futures))
    nbi, nbj = graph.numblocks[:2]
    rows = [np.concatenate(results[i * nbj : (i + 1) * nbj], axis=1) for i in range(nbi)]
    return np.concatenate(rows, axis=0)
