"""The scan journal: one JSON object per line, appended and fsync'ed, that alone says what a scan completed.

``journal.jsonl`` beside a dataset's Zarr group (docs/dataset.md). Every line has ``"event"`` and ``"time"``
(ISO 8601, UTC). Lines are only ever appended, each with one ``write`` on a descriptor opened with
``O_APPEND``, then fsync'ed, so a line that reached the journal survives a power cut.

A process that dies while writing leaves at most one torn line at the end: reading ignores it, and the first
append of a new ``Journal`` cuts it off before writing (so that it never becomes a corrupt line in the
middle). A corrupt line anywhere else is damage nobody should paper over: ``read`` raises ``InputError``
naming the file and the line.
"""

from __future__ import annotations

import json
import os
import threading
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from dualstage.processing.errors import InputError

from .durable import fsync_directory

#: The journal's file name inside a dataset directory.
JOURNAL_NAME = "journal.jsonl"


def utc_now() -> str:
    """The current time as ISO 8601 UTC with microseconds, as every journal line carries it."""
    return datetime.now(UTC).isoformat(timespec="microseconds")


def _decode(line: bytes) -> dict[str, Any] | None:
    """The event of one line, or None when it is not a JSON object with a string ``event``."""
    try:
        value = json.loads(line)
    except (UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(value, dict) or not isinstance(value.get("event"), str):
        return None
    return value


class Journal:
    """Append-only event log at ``path``; see the module docstring for what survives a crash.

    Reading is incremental: lines already parsed are kept, and each ``read`` parses only what was appended
    since (a scan asks "which blocks are done?" after every block). One ``Journal`` may be used from several
    threads (the runner appends while a monitor reads).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._repaired = False
        self._events: list[dict[str, Any]] = []
        self._offset = 0  # bytes of whole, good lines parsed into _events
        self._lines = 0  # how many lines those were
        self._lock = threading.Lock()

    def append(self, event: str, **fields: Any) -> dict[str, Any]:
        """Write one line ``{"event": event, "time": now, **fields}``, durably; returns what was written.

        ``fields`` must be JSON-serialisable; ``event`` and ``time`` are reserved.
        """
        if not event or not isinstance(event, str):
            raise ValueError(f"{self.path}: an event needs a name, got {event!r}")
        if {"event", "time"} & fields.keys():
            raise ValueError(f"{self.path}: 'event' and 'time' are set by the journal, not by fields")
        record = {"event": event, "time": utc_now(), **fields}
        data = (json.dumps(record, allow_nan=False, separators=(", ", ": ")) + "\n").encode()
        with self._lock:
            self._append(data)
        return record

    def _append(self, data: bytes) -> None:
        if not self._repaired:
            self._repair_tail()
        created = not self.path.exists()
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
            os.fsync(fd)
        finally:
            os.close(fd)
        if created:
            fsync_directory(self.path.parent)

    def read(self) -> list[dict[str, Any]]:
        """Every event in order. A torn or undecodable last line is ignored; one in the middle raises."""
        with self._lock:
            return self._read()

    def _read(self) -> list[dict[str, Any]]:
        try:
            size = self.path.stat().st_size
        except FileNotFoundError:
            self._events, self._offset, self._lines = [], 0, 0
            return []
        if size < self._offset:  # cut off or replaced: start again
            self._events, self._offset, self._lines = [], 0, 0
        with self.path.open("rb") as file:
            file.seek(self._offset)
            pending = file.read(size - self._offset)
        *whole, tail = pending.split(b"\n")  # tail: b"" when the data end with a newline
        lines = [(line, True) for line in whole] + ([(tail, False)] if tail else [])
        last = max((i for i, (line, _) in enumerate(lines) if line.strip()), default=-1)
        unterminated: list[dict[str, Any]] = []
        for index, (line, terminated) in enumerate(lines):
            value = _decode(line) if line.strip() else None
            if value is None and line.strip():
                if index == last:
                    break  # a torn last line: ignored, and looked at again by the next read
                raise InputError(
                    f"{self.path}: line {self._lines + 1}: corrupt journal line (not a JSON event): "
                    f"{line[:80]!r}"
                )
            if not terminated:
                # Written whole but for its newline (it is the last line): it counts, but stays pending.
                unterminated += [value] if value is not None else []
                break
            if value is not None:
                self._events.append(value)
            self._offset += len(line) + 1
            self._lines += 1
        return [*self._events, *unterminated]

    def _repair_tail(self) -> None:
        """Cut off a torn last line (or end a whole one missing its newline) before the first append."""
        self._repaired = True
        try:
            size = self.path.stat().st_size
        except FileNotFoundError:
            return
        if size == 0:
            return
        with self.path.open("rb+") as file:
            start = max(0, size - 65536)
            file.seek(start)
            data = file.read()
            body = data[:-1] if data.endswith(b"\n") else data
            cut = body.rfind(b"\n")
            if cut < 0 and start > 0:
                return  # a last line longer than 64 KiB is not one of ours; leave it to read() to judge
            last = body[cut + 1 :]
            if not last.strip() or _decode(last) is not None:
                if not data.endswith(b"\n"):
                    file.seek(0, os.SEEK_END)
                    file.write(b"\n")
                    file.flush()
                    os.fsync(file.fileno())
                return
            file.truncate(start + cut + 1)
            file.flush()
            os.fsync(file.fileno())
