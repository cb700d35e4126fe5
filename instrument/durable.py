"""Making written files durable: fsync the files, then the directories whose entries changed.

A file is on disk after a power cut only when its data *and* its directory entry are: ``fsync`` the file,
then its directory (which records a new name, or a rename over an old one), and, for every directory that
was itself new, the directory holding it, up to one whose entry is already known to be durable.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path


def fsync_file(path: Path, *, drop_cache: bool = False) -> None:
    """Flush the data and metadata of the file ``path`` to the device.

    ``drop_cache``: then tell the kernel its pages will not be read soon (``POSIX_FADV_DONTNEED``), for
    files written once and read much later. A scan writes tens of GB that way; dropping them keeps the
    page cache for what is read, and lets the next block's writes reuse the same pages instead of taking
    fresh memory (which on a virtual machine costs as much as the disk: ``dualstage bench ingest``).
    """
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
        if drop_cache and hasattr(os, "posix_fadvise"):
            os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
    finally:
        os.close(fd)


def fsync_directory(path: Path) -> None:
    """Flush the entries of the directory ``path`` (new, renamed or removed names) to the device."""
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_tree(root: Path, *, up_to: Path) -> None:
    """fsync every file and directory under ``root``, a tree just made, and the directories above it up to
    ``up_to`` (the deepest one that existed before), whose entries for the new ones changed."""
    root = Path(root).absolute()
    files: list[Path] = []
    directories: list[Path] = []
    for directory, _, names in os.walk(root):
        directories.append(Path(directory))
        files += [Path(directory, name) for name in names]
    for parent in root.parents:
        directories.append(parent)
        if parent == Path(up_to).absolute():
            break
    _all(fsync_file, files)
    _all(fsync_directory, directories)


class DurableTree:
    """The directories under ``root`` whose own entries this process has made durable.

    ``sync(files)`` makes the files durable (and drops them from the page cache: ``fsync_file``) with as
    few directory fsyncs as that allows: a directory made durable by an earlier call is not climbed again.
    Directories found on disk but not synced by this process are climbed once: a crash of an earlier
    process may have left them in the page cache only.
    """

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self._linked: set[Path] = {self.root}

    def sync(self, files: Iterable[Path]) -> None:
        """fsync ``files``, then every directory whose entries they (or new directories) changed.

        The fsyncs run concurrently: the file system commits them together (one journal commit for many
        files on ext4 and XFS) and the big file's data reach the disk while the small ones wait.
        """
        files = list(files)
        directories: set[Path] = set()
        climbed: set[Path] = set()
        for file in files:
            directory = file.parent
            directories.add(directory)
            while directory not in self._linked and directory != directory.parent:
                climbed.add(directory)
                directory = directory.parent
                directories.add(directory)
        _all(lambda file: fsync_file(file, drop_cache=True), files)
        _all(fsync_directory, sorted(directories))
        self._linked |= climbed


_POOL: ThreadPoolExecutor | None = None
_POOL_LOCK = threading.Lock()


def _all(sync: Callable[[Path], None], paths: list[Path]) -> None:
    """``sync`` every path, concurrently; re-raise the first failure once all have finished."""
    global _POOL  # noqa: PLW0603 - one pool of fsync threads for the process, made when first needed
    if len(paths) <= 1:
        for path in paths:
            sync(path)
        return
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = ThreadPoolExecutor(max_workers=8, thread_name_prefix="dualstage-fsync")
    futures = [_POOL.submit(sync, path) for path in paths]
    errors = [error for future in futures if (error := future.exception()) is not None]
    if errors:
        raise errors[0]
