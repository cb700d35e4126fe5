"""The write-behind writer on real Zarr stores on disk: order, durability, failures, flush and close.

What a skeptic would check: a block is journaled only once every one of its chunk files was fsync'ed, in
the order handed over; the next block is stored while the last one's fsync is still running (the
pipeline, shown with a held fsync, not with a clock); a failed fsync is raised as ``DatasetWriteError``
naming the block, journals neither it nor anything after it, and the retry writes them all, in order;
``close`` raises a failure not yet raised and leaves what it dropped missing, for a resume to write.
"""

from __future__ import annotations

import errno
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dualstage.instrument import durable
from dualstage.instrument.dataset import Dataset, DatasetWriteError, StagedWrite
from dualstage.instrument.dataset_write_behind import WriteBehind
from dualstage.instrument.journal import Journal

from .test_dataset import block_data, create, layout

WAIT_S = 30  # generous: a busy 2-core machine; nothing here is timed


def blocks(dataset: Dataset) -> list[tuple[int, int, int]]:
    return dataset.all_blocks()


def journaled(path: Path) -> list[tuple[int, int, int]]:
    """The blocks a fresh reader finds in the journal, in the journal's order (what a crash leaves)."""
    events = Journal(path / "journal.jsonl").read()
    return [(e["exposure"], *e["block"]) for e in events if e["event"] == "block"]


def submit_all(writer: WriteBehind, dataset: Dataset, todo: list[tuple[int, int, int]]) -> dict[Any, Any]:
    """Hand every block over (each retried once if an earlier write's failure is raised, as the engine
    does); the frames written, by block."""
    written = {}
    for e, bi, bj in todo:
        frames, telemetry = block_data(dataset.layout, e, bi, bj)
        written[e, bi, bj] = frames
        staged = dataset.stage_block(e, bi, bj, frames, telemetry)
        try:
            writer.submit(staged)
        except DatasetWriteError:
            writer.submit(staged)
    return written


def test_blocks_are_journaled_in_order_and_only_once_every_chunk_file_was_fsynced(tmp_path, monkeypatch):
    dataset = create(tmp_path / "scan")
    synced: set[Path] = set()
    lock = threading.Lock()
    real_fsync = durable.fsync_file

    def fsync_file(path: Path, **options: Any) -> None:
        real_fsync(path, **options)
        with lock:
            synced.add(Path(path))

    monkeypatch.setattr(durable, "fsync_file", fsync_file)
    unsynced_at_journal: list[Path] = []
    real_journal = dataset.journal_written

    def journal_written(staged: StagedWrite) -> None:
        e, (bi, bj) = staged.fields["exposure"], staged.fields["block"]
        with lock:
            unsynced_at_journal.extend(f for _, f in dataset.block_files(e, bi, bj) if f not in synced)
        real_journal(staged)

    monkeypatch.setattr(dataset, "journal_written", journal_written)
    writer = WriteBehind(dataset, depth=2)
    written = submit_all(writer, dataset, blocks(dataset))
    writer.flush()
    assert writer.in_flight == 0
    writer.close()
    assert unsynced_at_journal == []
    assert journaled(dataset.path) == blocks(dataset)  # each once, in the order handed over
    reopened = Dataset.open(dataset.path)
    for block, frames in written.items():
        np.testing.assert_array_equal(reopened.read_block(*block), frames)


def test_the_next_block_is_stored_while_the_last_one_is_fsynced_and_only_journaled_after(tmp_path):
    dataset = create(tmp_path / "scan")
    first, second = blocks(dataset)[:2]
    held, release, second_stored = threading.Event(), threading.Event(), threading.Event()
    real_durable, real_store = dataset.make_durable, dataset.store

    def make_durable(staged: StagedWrite) -> None:
        if staged.fields["block"] == list(first[1:]):
            held.set()
            assert release.wait(WAIT_S)
        real_durable(staged)

    def store(staged: StagedWrite) -> None:
        real_store(staged)
        if staged.fields["block"] == list(second[1:]):
            second_stored.set()

    dataset.make_durable = make_durable  # type: ignore[method-assign]
    dataset.store = store  # type: ignore[method-assign]
    writer = WriteBehind(dataset, depth=2)
    submit_all(writer, dataset, [first, second])  # returns at once: both fit in the depth
    assert held.wait(WAIT_S) and second_stored.wait(WAIT_S)  # block 2 stored during block 1's fsync
    assert writer.in_flight == 2
    assert journaled(dataset.path) == []  # a crash now: neither block listed, both taken again on resume
    release.set()
    writer.flush()
    assert journaled(dataset.path) == [first, second]
    writer.close()


def test_submit_waits_for_room_so_at_most_depth_blocks_are_held(tmp_path):
    dataset = create(tmp_path / "scan")
    release = threading.Event()
    real_durable = dataset.make_durable
    peak = {"in_flight": 0}

    def make_durable(staged: StagedWrite) -> None:
        assert release.wait(WAIT_S)
        real_durable(staged)

    dataset.make_durable = make_durable  # type: ignore[method-assign]
    writer = WriteBehind(dataset, depth=2)
    todo = blocks(dataset)[:4]
    third, done = threading.Event(), threading.Event()

    def produce() -> None:
        for k, (e, bi, bj) in enumerate(todo):
            if k == 2:
                third.set()
            writer.submit(dataset.stage_block(e, bi, bj, *block_data(dataset.layout, e, bi, bj)))
            peak["in_flight"] = max(peak["in_flight"], writer.in_flight)
        done.set()

    producer = threading.Thread(target=produce)
    producer.start()
    assert third.wait(WAIT_S)
    assert writer.in_flight == 2  # the first two handed over, the first held in its fsync
    assert not done.is_set()  # the third cannot be taken until the first is journaled
    release.set()
    producer.join(WAIT_S)
    writer.flush()
    assert peak["in_flight"] <= 2 and journaled(dataset.path) == todo
    writer.close()


def test_a_failing_fsync_is_raised_naming_the_block_journals_nothing_after_it_and_the_retry_writes_all(
    tmp_path, monkeypatch
):
    dataset = create(tmp_path / "scan")
    todo = blocks(dataset)[:5]
    failed = todo[1]
    real_sync = dataset._durable.sync
    calls = {"n": 0}

    def sync(files: Any) -> None:
        files = list(files)
        calls["n"] += 1
        if calls["n"] == 2:  # the second block's fsync, once
            raise OSError(errno.EIO, "Input/output error")
        real_sync(files)

    monkeypatch.setattr(dataset._durable, "sync", sync)
    writer = WriteBehind(dataset, depth=2)
    raised: list[DatasetWriteError] = []
    written = {}
    for e, bi, bj in todo:
        frames, telemetry = block_data(dataset.layout, e, bi, bj)
        written[e, bi, bj] = frames
        staged = dataset.stage_block(e, bi, bj, frames, telemetry)
        try:
            writer.submit(staged)
        except DatasetWriteError as exc:
            raised.append(exc)
            writer.drain()  # every write in flight after the failed one is set aside, not journaled
            assert journaled(dataset.path) == todo[:1]
            writer.submit(staged)  # the retry: the failed block and those set aside first, then this one
    writer.flush()
    writer.close()
    assert len(raised) == 1
    message = str(raised[0])
    assert f"block ({failed[1]}, {failed[2]}) of exposure {failed[0]}" in message
    assert "making it durable failed" in message and "Input/output error" in message
    assert journaled(dataset.path) == todo  # each once, in order, the failed one re-written
    reopened = Dataset.open(dataset.path)
    for block, frames in written.items():
        np.testing.assert_array_equal(reopened.read_block(*block), frames)


def test_a_failure_is_raised_by_flush_and_the_next_flush_writes_it_again(tmp_path, monkeypatch):
    dataset = create(tmp_path / "scan")
    real_store = dataset.store
    calls = {"n": 0}

    def store(staged: StagedWrite) -> None:
        calls["n"] += 1
        if calls["n"] == 1:
            raise DatasetWriteError(f"{dataset.path}: {staged.what}: writing raw/frames failed: disk full")
        real_store(staged)

    monkeypatch.setattr(dataset, "store", store)
    writer = WriteBehind(dataset)
    block = blocks(dataset)[0]
    writer.submit(dataset.stage_block(*block, *block_data(dataset.layout, *block)))
    with pytest.raises(DatasetWriteError, match=r"block \(0, 0\) of exposure 0: writing raw/frames failed"):
        writer.flush()
    assert journaled(dataset.path) == []
    writer.flush()  # raised once; this flush writes it again
    assert journaled(dataset.path) == [block]
    writer.close()


def test_close_raises_a_failure_not_yet_raised_and_what_it_dropped_stays_missing_for_a_resume(
    tmp_path, monkeypatch
):
    dataset = create(tmp_path / "scan")
    todo = blocks(dataset)[:2]
    real_sync = dataset._durable.sync
    release = threading.Event()

    def sync(files: Any) -> None:  # held until both blocks are handed over, then the disk is full
        assert release.wait(WAIT_S)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(dataset._durable, "sync", sync)
    writer = WriteBehind(dataset, depth=2)
    for e, bi, bj in todo:
        writer.submit(dataset.stage_block(e, bi, bj, *block_data(dataset.layout, e, bi, bj)))
    release.set()  # the first fails; the second, stored behind it, is set aside
    with pytest.raises(DatasetWriteError, match="No space left on device"):
        writer.close()
    writer.close()  # a second close: nothing more to raise
    with pytest.raises(RuntimeError, match="closed"):
        writer.submit(dataset.stage_block(*todo[0], *block_data(dataset.layout, *todo[0])))
    assert journaled(dataset.path) == []
    reopened = Dataset.open(dataset.path, writable=True)
    assert set(todo) <= set(reopened.missing_blocks())
    monkeypatch.setattr(dataset._durable, "sync", real_sync)
    for e, bi, bj in todo:  # a resume writes them again, in the foreground or behind
        reopened.write_block(e, bi, bj, *block_data(dataset.layout, e, bi, bj))
    assert journaled(dataset.path) == todo


def test_dark_frames_go_through_the_same_queue_in_order_and_flush_with_nothing_in_flight_returns(tmp_path):
    dataset = create(tmp_path / "scan")
    writer = WriteBehind(dataset)
    writer.flush()  # nothing handed over yet
    lay = dataset.layout
    dark = np.full((lay.dark_frames, lay.height, lay.width, 3), 7, dtype=lay.dtype)
    writer.submit(dataset.stage_dark(0, dark))
    block = blocks(dataset)[0]
    writer.submit(dataset.stage_block(*block, *block_data(lay, *block)))
    writer.flush()
    writer.close()
    events = [e["event"] for e in Journal(dataset.path / "journal.jsonl").read()]
    assert events == ["dark", "block"]
    np.testing.assert_array_equal(Dataset.open(dataset.path).dark[0], dark)


def test_depth_must_be_at_least_one(tmp_path):
    with pytest.raises(ValueError, match="depth"):
        WriteBehind(create(tmp_path / "scan", layout()), depth=0)
