"""One writer per dataset: ``dualstage.lock`` in the dataset's folder names the process that writes it.

A scan (new or resumed, from the command line or the window) and ``process`` hold the lock while they
write; readers (``info``, ``render``, the relighting window) do not need it. The file is made with
``O_EXCL``, so of two writers that start together one wins, and holds JSON: the holder's pid, host, what it
does and since when. A second writer is refused with ``DatasetLocked``, which names the holder. A lock left
by a process that no longer runs on this host (a kill -9, a power cut) is taken over, and ``notes`` says
so; one held from another host cannot be checked from here, and its message says how to remove it once
that process is known to be gone. Within one process the lock is not re-entrant: the window scanning a
dataset does not also process it. Once a writer holds the lock, it removes the half-written chunk files
(``*.partial``) a killed writer left (``remove_partial_chunks``).
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import threading
from pathlib import Path
from types import TracebackType
from typing import Any

from dualstage.processing.errors import InputError

from .journal import utc_now

LOCK_NAME = "dualstage.lock"

_HELD: set[Path] = set()  # the datasets this process holds, by resolved path
_HELD_GUARD = threading.Lock()


class DatasetLocked(InputError):
    """Another writer holds the dataset's lock; the message names it and what to do."""


def _running(pid: int) -> bool:
    """Whether a process ``pid`` runs on this host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it runs, as another user
        return True
    return True


class WriterLock:
    """The lock of the dataset at ``dataset`` for ``purpose`` ("scan", "process"); ``acquire`` or use it
    as a context manager. ``notes`` holds a line for each stale lock it took over."""

    def __init__(self, dataset: Path, purpose: str) -> None:
        self.dataset = Path(dataset)
        self.file = self.dataset / LOCK_NAME
        self.purpose = purpose
        self.notes: list[str] = []
        self._held = False

    def acquire(self) -> WriterLock:
        key = self.dataset.resolve()
        with _HELD_GUARD:
            if key in _HELD:
                holder = self._holder()
                doing = holder.get("purpose", "writing") if holder else "writing"
                raise DatasetLocked(
                    f"{self.dataset}: this application is already {_doing(doing)} it: wait until that ends"
                )
            for _ in range(2):
                if self._create():
                    _HELD.add(key)
                    self._held = True
                    return self
                self._take_over_if_stale()
        raise DatasetLocked(f"{self.dataset}: its lock {self.file} could not be taken")

    def release(self) -> None:
        """Remove the lock if this holds it (idempotent)."""
        with _HELD_GUARD:
            if not self._held:
                return
            self._held = False
            _HELD.discard(self.dataset.resolve())
            with contextlib.suppress(FileNotFoundError):
                self.file.unlink()

    def __enter__(self) -> WriterLock:
        return self.acquire()

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.release()

    def _create(self) -> bool:
        record = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "purpose": self.purpose,
            "since": utc_now(),
        }
        try:
            fd = os.open(self.file, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            return False
        with os.fdopen(fd, "w") as out:
            json.dump(record, out)
            out.flush()
            os.fsync(out.fileno())
        return True

    def _holder(self) -> dict[str, Any] | None:
        try:
            holder = json.loads(self.file.read_text())
        except (OSError, ValueError):
            return None
        return holder if isinstance(holder, dict) else None

    def _take_over_if_stale(self) -> None:
        holder = self._holder()
        if holder is None:  # unreadable: its writer died while making it
            self.notes.append(f"{self.dataset}: took over an unreadable lock ({self.file})")
        else:
            pid, host = holder.get("pid"), holder.get("host")
            who = (
                f"pid {pid} on {host}, {_doing(str(holder.get('purpose', 'writing')))} it "
                f"since {holder.get('since', '?')}"
            )
            if host != socket.gethostname():
                raise DatasetLocked(
                    f"{self.dataset}: in use by {who}: wait until it ends; if that process is gone, "
                    f"remove {self.file}"
                )
            if isinstance(pid, int) and _running(pid):
                raise DatasetLocked(f"{self.dataset}: in use by {who}: wait until it ends, or stop it")
            self.notes.append(f"{self.dataset}: took over the lock of {who}: that process no longer runs")
        with contextlib.suppress(FileNotFoundError):
            self.file.unlink()


def _doing(purpose: str) -> str:
    return {"scan": "scanning", "process": "processing"}.get(purpose, purpose)


def remove_partial_chunks(dataset: Path) -> list[str]:
    """Remove the chunk files a killed writer left half-written (zarr writes ``<chunk>.<uuid>.partial``
    and renames it when whole) under ``dataset``; a line saying how many, or none. Only safe while
    holding the dataset's lock: a live writer's ``.partial`` is a chunk being written."""
    stale = [file for file in Path(dataset).rglob("*.partial") if file.is_file()]
    for file in stale:
        with contextlib.suppress(FileNotFoundError):
            file.unlink()
    return (
        [f"{dataset}: removed {len(stale)} half-written chunk file(s) a stopped writer left"] if stale else []
    )
