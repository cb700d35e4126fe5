"""What a dataset's telemetry and journal say about its frames: sessions, frames lost and taken again.

Read from the written blocks (those the journal lists) of ``telemetry/frame_index``, ``attempts`` and
``session`` (``plans/frame_stamps.py`` says how the scan numbers its frames) and from the journal:

- ``sessions``: per session (a start or a ``--resume``) that wrote frames, how many, and their
  ``frame_index`` range; ``journaled_sessions`` counts every session, those that wrote nothing included;
- ``lost``: grabs the camera lost and the scan made again (``attempts - 1`` summed): no frame is missing
  for them, each lost one was grabbed again at once;
- ``discarded``: frames a session took and did not keep, the ``frame_index`` values missing inside that
  session's range (a block taken again whole after a fault: a controller reset, the beam found off, a
  camera that restarted). Frames a session took after its last written block (a crash, an abort mid-block)
  leave no trace: the next session numbers on from the largest written index;
- ``regrabbed``: frames that took more than one grab; ``rewritten_blocks``: blocks the journal lists as
  written more than once (taken again after ``verify --repair``, or by two writers before the lock);
- ``duplicate_indices``: ``frame_index`` values that more than one written frame holds. None in a scan
  of this version; a dataset made before sessions were recorded numbered each session from 0 again
  (``has_sessions`` False, and no per-session figures).

``session_start`` is where the next session of a scan continues.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .dataset import Dataset
from .plans.frame_stamps import SessionStart

_SESSION_EVENTS = ("start", "resume")


@dataclass(frozen=True)
class SessionFrames:
    """The frames one session wrote: how many, their ``frame_index`` range, and the gaps in it."""

    session: int
    frames: int
    first_index: int
    last_index: int
    discarded: int  # indices in [first_index, last_index] no written frame of this session holds
    lost: int  # grabs the camera lost and that were made again


@dataclass(frozen=True)
class FrameAudit:
    """See the module docstring. ``unreadable_blocks``: written blocks whose telemetry could not be read
    (a damaged chunk: ``dualstage verify`` names it); they are left out of every figure."""

    frames: int
    journaled_sessions: int
    has_sessions: bool
    sessions: tuple[SessionFrames, ...]
    duplicate_indices: int
    lost: int
    discarded: int
    regrabbed: int
    rewritten_blocks: tuple[tuple[int, int, int, int], ...]  # (exposure, bi, bj, times written)
    unreadable_blocks: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible: ``dualstage info --json``'s ``frame_audit``."""
        data = asdict(self)
        data["rewritten_blocks"] = [
            {"exposure": e, "block": [bi, bj], "times": n} for e, bi, bj, n in self.rewritten_blocks
        ]
        return data


def _written(
    dataset: Dataset, names: tuple[str, ...]
) -> tuple[dict[str, NDArray[Any]], NDArray[np.bool_], int]:
    """``names``' telemetry, shape (E, R, C), a mask of the written frames among it, and how many written
    blocks could not be read (left out of the mask)."""
    layout = dataset.layout
    mask = np.zeros((layout.exposures, layout.rows, layout.cols), dtype=bool)
    done = sorted(dataset.done_blocks())
    for e, bi, bj in done:
        rows, cols = layout.block_slices(bi, bj)
        mask[e, rows, cols] = True
    try:
        return {name: np.asarray(dataset.telemetry(name)[...]) for name in names}, mask, 0
    except ValueError:  # a damaged chunk (its checksum): read block by block, leaving the damaged out
        pass
    values = {name: np.full(mask.shape, -1, dtype=dataset.telemetry(name).dtype) for name in names}
    unreadable = 0
    for e, bi, bj in done:
        rows, cols = layout.block_slices(bi, bj)
        try:
            read = {name: np.asarray(dataset.telemetry(name)[e, rows, cols]) for name in names}
        except ValueError:
            unreadable += 1
            mask[e, rows, cols] = False
            continue
        for name, block in read.items():
            values[name][e, rows, cols] = block
    return values, mask, unreadable


def session_start(dataset: Dataset) -> SessionStart:
    """Where a new session of ``dataset``'s scan continues: the number of sessions its journal holds, and
    the largest ``frame_index`` written + 1 (0 when nothing is written)."""
    sessions = sum(event["event"] in _SESSION_EVENTS for event in dataset.journal.read())
    values, mask, _ = _written(dataset, ("frame_index",))
    indices = values["frame_index"][mask]
    return SessionStart(session=sessions, first_frame=int(indices.max()) + 1 if indices.size else 0)


def frame_audit(dataset: Dataset) -> FrameAudit:
    """The audit of ``dataset``'s written frames (see the module docstring)."""
    has_sessions = "session" in dataset.telemetry_names
    names = ("frame_index", "attempts", *(("session",) if has_sessions else ()))
    values, mask, unreadable = _written(dataset, names)
    mask &= values["attempts"] > 0  # a chunk file gone reads as never acquired (``missing_chunks``)
    index = values["frame_index"][mask].astype(np.int64)
    attempts = values["attempts"][mask].astype(np.int64)
    lost_per_frame = np.maximum(attempts - 1, 0)
    _, counts = np.unique(index, return_counts=True)
    sessions: list[SessionFrames] = []
    if has_sessions:
        session = values["session"][mask].astype(np.int64)
        for number in np.unique(session):
            mine = index[session == number]
            first, last = int(mine.min()), int(mine.max())
            sessions.append(
                SessionFrames(
                    session=int(number),
                    frames=int(mine.size),
                    first_index=first,
                    last_index=last,
                    discarded=last - first + 1 - int(np.unique(mine).size),
                    lost=int(lost_per_frame[session == number].sum()),
                )
            )
    events = dataset.journal.read()
    written = Counter(
        (int(ev["exposure"]), int(ev["block"][0]), int(ev["block"][1]))
        for ev in events
        if ev["event"] == "block"
    )
    return FrameAudit(
        frames=int(index.size),
        journaled_sessions=sum(ev["event"] in _SESSION_EVENTS for ev in events),
        has_sessions=has_sessions,
        sessions=tuple(sessions),
        duplicate_indices=int((counts > 1).sum()),
        lost=int(lost_per_frame.sum()),
        discarded=sum(s.discarded for s in sessions),
        regrabbed=int((attempts > 1).sum()),
        rewritten_blocks=tuple((*block, n) for block, n in sorted(written.items()) if n > 1),
        unreadable_blocks=unreadable,
    )
