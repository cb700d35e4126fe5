"""The Dask graph of ``process`` and where it runs: threads here, or a ``dask.distributed`` cluster.

``block_graph`` maps :func:`.field_kernel.process_block` over the blocks of scan pixels with ``blockwise``:
one task a block, which reads every exposure of its block of ``raw/frames`` ``(E, br, bc, H, W, 3)`` (the
E storage chunks) where it runs (no read tasks, and on a cluster no frames
travel between workers or through the scheduler); the mean dark frame of each exposure, where the dataset
has dark frames, is one more (small) input every block task shares, and ``telemetry/exposure`` (4 bytes
a frame) is read once and each task's block of it goes with the task. Each task stores its own block of
``field/`` and returns the per-pixel summary and its stages' seconds, so the result is small. ``Scheduler``
computes the blocks asked for (a continued ``process`` asks only for those not done), here or on a
cluster, reports each finished block, and stops when cancelled.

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
from .stage_clock import STAGES

Progress = Callable[[int, int], None]
Summary = np.ndarray[Any, np.dtype[np.float64]]
#: ``on_block(i, j, summary)``: block (i, j) is stored; ``summary`` is its (br, bc, S) per-pixel summary.
BlockDone = Callable[[int, int, Summary], None]

da: Any = dask.array
compute: Any = dask.compute  # type: ignore[attr-defined]

#: glibc tuning dask.distributed sets for its workers by default: it fixes the mmap threshold at 128 KiB,
#: so every frame-sized temporary of the HDR merge is mapped and faulted in afresh (docs/processing.md).
TRIM_VARIABLE = "MALLOC_TRIM_THRESHOLD_"

#: The address schemes ``dask.distributed`` knows.
SCHEMES = ("tcp", "tls", "ws", "wss", "inproc", "ucx")

#: Scheduler names run on this machine; anything else must be a distributed address (``tcp://...``).
LOCAL_SCHEDULERS = {None: "threads", "threads": "threads", "sync": "synchronous"}


def block_graph(dataset: Dataset, recipe: FieldRecipe, target: FieldTarget) -> Any:
    """The Dask array ``(R, C, len(SUMMARY) + len(STAGES))`` whose block tasks read, process and store
    the field (``field_kernel.process_block``)."""
    layout = dataset.layout
    br, bc = (int(b) for b in layout.block)
    # the exposures are small (4 bytes a frame): read here once, each task gets its block's with its task
    times = np.asarray(dataset.telemetry("exposure")[...], dtype=np.float32)
    exposure = da.from_array(times, chunks=(int(layout.exposures), br, bc))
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
        index,
        "ij",
        exposure,
        "eij",
        *dark_args,
        new_axes={"s": len(SUMMARY) + len(STAGES)},
        concatenate=True,
        dtype=np.float64,
        meta=np.empty((0, 0, 0)),
        recipe=recipe,
        target=target,
        cols=int(layout.cols),
        name="process-block-" + tokenize(target, recipe, str(dataset.path)),
    )


class _BlockReporter(Callback):
    """Reports each finished block task of a local scheduler, and stops it when cancelled (unless that
    block was the last: a finished run is kept). Passed to its one compute (``callbacks=``), never
    registered globally: dask's registry of active callbacks is shared by every thread, and two
    processings at once (two datasets) would lose each other's reporters."""

    def __init__(
        self, name: str, blocks: int, on_block: BlockDone, cancelled: Callable[[], bool] | None
    ) -> None:
        super().__init__()  # type: ignore[no-untyped-call]
        self._name, self._on_block, self._cancelled = name, on_block, cancelled
        self._left = blocks

    def _posttask(self, key: Any, result: Any, dsk: Any, state: Any, worker_id: Any) -> None:
        if isinstance(key, tuple) and len(key) >= 3 and key[0] == self._name:
            self._on_block(int(key[1]), int(key[2]), np.asarray(result))
            self._left -= 1
            if self._left > 0 and self._cancelled is not None and self._cancelled():
                raise ProcessingStopped("cancelled")


def full_scheduler_address(address: str) -> str:
    """A typed scheduler address with its protocol: ``host:8786`` is ``tcp://host:8786``, as dask reads it."""
    address = address.strip()
    return address if "://" in address or not address else f"tcp://{address}"


def scheduler_address_problem(address: str) -> str:
    """What is wrong with a typed ``dask.distributed`` scheduler address ("" when it looks like one:
    ``tcp://host:port`` or ``host:port``, or ``tls://``, ``ws://``, ``inproc://``)."""
    scheme, _, rest = full_scheduler_address(address).partition("://")
    if not rest:
        return "type the scheduler's address, e.g. tcp://host:8786"
    if scheme not in SCHEMES:
        return f"{scheme}:// is not a scheduler protocol (tcp://host:8786)"
    host, _, port = rest.rpartition(":")
    if scheme != "inproc" and (not host or not port.isdigit()):
        return f"{address.strip()}: give the host and the port, e.g. tcp://host:8786"
    return ""


class Scheduler:
    """Where a graph runs: ``None`` or ``"threads"`` (Dask's threaded scheduler), ``"sync"`` (one thread),
    or a ``dask.distributed`` scheduler address, connected to on entering (``with Scheduler(...)``)."""

    def __init__(self, scheduler: str | None) -> None:
        if scheduler not in LOCAL_SCHEDULERS and "://" not in str(scheduler):
            raise InputError(
                f"scheduler: expected threads, sync or a dask.distributed address such as tcp://host:8786, "
                f"got {scheduler!r}"
            )
        # checked before a client is made: a half-made one hangs the interpreter's exit for 20 s
        problem = "" if scheduler in LOCAL_SCHEDULERS else scheduler_address_problem(str(scheduler))
        if problem:
            raise InputError(f"scheduler: {problem}")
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
            except Exception as exc:  # a malformed address: distributed raises ValueError and others
                raise InputError(
                    f"scheduler {self.name}: not a scheduler address such as tcp://host:8786 ({exc})"
                ) from None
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

    def compute_blocks(
        self,
        graph: Any,
        blocks: list[tuple[int, int]],
        on_block: BlockDone,
        cancelled: Callable[[], bool] | None = None,
    ) -> None:
        """Run ``block_graph``'s tasks of ``blocks`` ((i, j) block indices); ``on_block(i, j, summary)``
        is called in this thread as each returns (its chunk of the field is stored by then). When
        ``cancelled()`` turns true, no more blocks are reported and ``ProcessingStopped`` is raised (tasks
        already running on threads finish in the background; on a cluster they are cancelled)."""
        if not blocks:
            return
        delayed = graph.to_delayed()
        selected = [delayed[i, j, 0] for i, j in blocks]
        if self.local:
            reporter = _BlockReporter(graph.name, len(blocks), on_block, cancelled)
            compute(*selected, scheduler=self.name, callbacks=[reporter._callback])
            return
        if self._client is None:
            raise RuntimeError("Scheduler.compute_blocks: enter the scheduler (with Scheduler(...)) first")
        _on_cluster(self._client, selected, blocks, on_block, cancelled)


class ProcessingStopped(Exception):
    """``cancelled()`` turned true: the blocks reported so far are stored, the others are not."""


def _on_cluster(
    client: Any,
    selected: list[Any],
    blocks: list[tuple[int, int]],
    on_block: BlockDone,
    cancelled: Callable[[], bool] | None,
) -> None:
    cluster: Any = importlib.import_module("distributed")
    futures = client.compute(selected)
    where = {future.key: blocks[k] for k, future in enumerate(futures)}
    for done, future in enumerate(cluster.as_completed(futures, loop=client.loop), start=1):
        i, j = where[future.key]
        on_block(i, j, np.asarray(future.result()))
        if done < len(futures) and cancelled is not None and cancelled():
            client.cancel(futures)
            raise ProcessingStopped("cancelled")
