"""The scan journal: durable appends, a torn last line ignored (cut before the next append), damage named."""

import json
import os
from datetime import datetime
from pathlib import Path

import pytest

from dualstage.instrument import journal as journal_module
from dualstage.instrument.journal import Journal
from dualstage.processing.errors import InputError


def test_append_writes_one_json_line_with_event_and_utc_time(tmp_path):
    journal = Journal(tmp_path / "journal.jsonl")
    written = journal.append("block", exposure=1, block=[2, 3])
    journal.append("pause", reason="operator")
    lines = (tmp_path / "journal.jsonl").read_text().splitlines()
    assert len(lines) == 2
    first = json.loads(lines[0])
    assert first == written
    assert first["event"] == "block" and first["exposure"] == 1 and first["block"] == [2, 3]
    assert datetime.fromisoformat(first["time"]).utcoffset().total_seconds() == 0
    assert [e["event"] for e in Journal(tmp_path / "journal.jsonl").read()] == ["block", "pause"]


def test_append_fsyncs_the_line_and_the_new_file_s_directory(tmp_path, monkeypatch):
    synced = []
    real_fsync = os.fsync

    def fsync(fd):
        synced.append(str(Path(f"/proc/self/fd/{fd}").readlink()))
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    journal = Journal(tmp_path / "journal.jsonl")
    journal.append("start")
    assert synced == [str(tmp_path / "journal.jsonl"), str(tmp_path)]
    journal.append("done")
    assert synced[2:] == [str(tmp_path / "journal.jsonl")]  # the directory entry exists already


def test_append_opens_with_o_append(tmp_path, monkeypatch):
    flags = []
    real_open = os.open
    monkeypatch.setattr(os, "open", lambda path, flag, *a: flags.append(flag) or real_open(path, flag, *a))
    Journal(tmp_path / "journal.jsonl").append("start")
    assert flags[0] & os.O_APPEND


def test_reserved_and_unserialisable_fields_are_refused(tmp_path):
    journal = Journal(tmp_path / "journal.jsonl")
    with pytest.raises(ValueError, match="'event' and 'time'"):
        journal.append("block", time="now")
    with pytest.raises(TypeError):
        journal.append("block", value=object())
    assert journal.read() == []


def test_a_torn_last_line_is_ignored_and_cut_before_the_next_append(tmp_path):
    path = tmp_path / "journal.jsonl"
    Journal(path).append("block", exposure=0, block=[0, 0])
    with path.open("ab") as file:
        file.write(b'{"event": "block", "exposure": 0, "bl')  # the process died mid-write
    assert [e["block"] for e in Journal(path).read()] == [[0, 0]]
    resumed = Journal(path)
    resumed.append("resume")
    assert [e["event"] for e in resumed.read()] == ["block", "resume"]
    assert b'"bl\n' not in path.read_bytes() and path.read_bytes().count(b"\n") == 2


def test_an_undecodable_newline_terminated_last_line_is_ignored_and_cut(tmp_path):
    path = tmp_path / "journal.jsonl"
    Journal(path).append("start")
    with path.open("ab") as file:
        file.write(b"\x00\x00\x00\x00\n")  # a power cut can leave zeros where the data should be
    assert [e["event"] for e in Journal(path).read()] == ["start"]
    journal = Journal(path)
    journal.append("resume")
    assert [e["event"] for e in journal.read()] == ["start", "resume"]


def test_a_whole_last_line_missing_only_its_newline_counts_and_is_ended(tmp_path):
    path = tmp_path / "journal.jsonl"
    path.write_bytes(b'{"event": "start", "time": "t"}\n{"event": "block", "time": "t", "exposure": 0}')
    assert [e["event"] for e in Journal(path).read()] == ["start", "block"]
    journal = Journal(path)
    journal.append("done")
    assert [e["event"] for e in journal.read()] == ["start", "block", "done"]


def test_a_corrupt_line_in_the_middle_is_an_error_naming_file_and_line(tmp_path):
    path = tmp_path / "journal.jsonl"
    path.write_text('{"event": "start", "time": "t"}\nnot json\n{"event": "done", "time": "t"}\n')
    with pytest.raises(InputError, match=r"journal\.jsonl: line 2: corrupt journal line"):
        Journal(path).read()
    path.write_text('{"event": "start", "time": "t"}\n[1, 2]\n{"event": "done", "time": "t"}\n')
    with pytest.raises(InputError, match="line 2"):
        Journal(path).read()


def test_reading_is_incremental_and_sees_what_another_writer_appended(tmp_path):
    path = tmp_path / "journal.jsonl"
    writer, reader = Journal(path), Journal(path)
    assert reader.read() == []
    writer.append("start")
    assert [e["event"] for e in reader.read()] == ["start"]
    with path.open("ab") as file:
        file.write(b'{"event": "blo')  # being written right now
    assert [e["event"] for e in reader.read()] == ["start"]
    with path.open("ab") as file:
        file.write(b'ck", "time": "t"}\n')
    assert [e["event"] for e in reader.read()] == ["start", "block"]


def test_utc_now_is_iso_8601_utc():
    stamp = journal_module.utc_now()
    assert stamp.endswith("+00:00") and datetime.fromisoformat(stamp).tzinfo is not None
