"""One writer per dataset: the lock file, a second writer refused with the holder named, a dead holder's
lock taken over (a scan killed mid-way: tests/app/test_cli_scan.py)."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys

import pytest

from dualstage.app.cli import main as cli
from dualstage.instrument.dataset_lock import LOCK_NAME, DatasetLocked, WriterLock
from dualstage.instrument.process_dataset import process_dataset

from ..virtual_datasets import record


@pytest.fixture
def scan(tmp_path):
    dataset, _ = record(tmp_path / "scan", rows=2, cols=2)
    return dataset.path


def _lock_of(scan, pid, host=None, purpose="scan"):
    holder = {
        "pid": pid,
        "host": host or socket.gethostname(),
        "purpose": purpose,
        "since": "2026-12-24T10:00:00Z",
    }
    (scan / LOCK_NAME).write_text(json.dumps(holder))


def _dead_pid():
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_the_lock_names_its_holder_and_a_second_writer_in_this_process_is_refused(scan):
    with WriterLock(scan, "scan"):
        holder = json.loads((scan / LOCK_NAME).read_text())
        assert holder["pid"] == os.getpid() and holder["purpose"] == "scan"
        with pytest.raises(DatasetLocked, match=r"this application is already scanning it: wait"):
            process_dataset(scan)
    assert not (scan / LOCK_NAME).exists()  # released
    assert process_dataset(scan)["notes"] == [] and not (scan / LOCK_NAME).exists()


def test_a_live_holder_refuses_every_writer_and_the_message_names_it(scan, capsys):
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        _lock_of(scan, holder.pid)
        with pytest.raises(DatasetLocked, match=rf"in use by pid {holder.pid} on .*scanning it since"):
            process_dataset(scan)
        assert cli.main(["process", str(scan)]) == 2
        line = capsys.readouterr().err.strip().splitlines()[-1]
        assert f"in use by pid {holder.pid}" in line and "wait until it ends, or stop it" in line
        _lock_of(scan, 12345, host="another-host.example")  # cannot be checked from here: say how to clear it
        with pytest.raises(DatasetLocked, match=rf"if that process is gone, remove {scan / LOCK_NAME}"):
            process_dataset(scan)
    finally:
        holder.kill()
        holder.wait()


def test_a_dead_holders_lock_is_taken_over_with_a_line_that_says_so(scan):
    pid = _dead_pid()
    _lock_of(scan, pid, purpose="process")
    notes = process_dataset(scan)["notes"]
    assert len(notes) == 1 and f"took over the lock of pid {pid}" in notes[0] and "no longer runs" in notes[0]
    (scan / LOCK_NAME).write_text("{half")  # its writer died while making it
    assert "took over an unreadable lock" in process_dataset(scan)["notes"][0]
